"""The look survives rigging: primitives, UV sets, colours, materials and textures.

Hermetic inputs are written here (tests/_look_fixtures.py): a procedural humanoid cut
into three primitives over two meshes, with two UV sets, vertex colours, three
materials and three images, as GLB, glTF + .bin + image files, and OBJ + MTL + PNG;
a textured FBX made by Blender (tests/data/textured_parts.fbx, see
tests/data/make_textured_fbx.py). Real textured characters from ../shared are rigged
when it is present. The rig uses the shipped weights: what is checked (that every
primitive comes back with its own vertices, UVs and material, and that the input
pose is reproduced) does not depend on how good the joints are.
"""
from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _look_fixtures import textured_parts, write_obj_mtl, write_textured_gltf

HERE = Path(__file__).resolve().parent
FBX_FIXTURE = HERE / "data" / "textured_parts.fbx"


# ----------------------------------------------------------------------------- helpers


def _glb(path: Path) -> tuple[dict, list[bytes]]:
    """(JSON, buffers) of a GLB/glTF through autorig's reader."""
    from autorig.io.gltf import _Doc

    d = _Doc(Path(path))
    return d, d.buffers


def _prims(doc) -> list[dict]:
    return [p for m in doc.j["meshes"] for p in m["primitives"]]


def _image_bytes(doc) -> list[bytes]:
    return [doc.image_bytes(im) for im in doc.j.get("images", [])]


def _validator(path: Path) -> dict | None:
    from test_io_gltf import _validator_node_path

    node_path = _validator_node_path()
    if node_path is None:
        return None
    proc = subprocess.run(["node", str(HERE / "gltf_validate.js"), str(path)], capture_output=True, text=True,
                          env=dict(os.environ, NODE_PATH=node_path), timeout=120)
    if proc.returncode == 2:
        return None
    return json.loads(proc.stdout)


def _same_point_sets(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """Every row of a has a row of b within tol, and the other way round."""
    from scipy.spatial import cKDTree

    return bool(cKDTree(b).query(a)[0].max() <= tol and cKDTree(a).query(b)[0].max() <= tol)


@pytest.fixture(scope="module")
def pipeline():
    from autorig.pipeline import Pipeline

    return Pipeline(weights=None, threads=1)


def rig(pipeline, src: Path, out: Path, formats=("glb", "obj", "json")):
    from autorig.commands.rig_folder import rig_to_folder

    result, written, _ = rig_to_folder(src, out, formats=list(formats), pipeline=pipeline)
    return result


def check_look_survives(src: Path, out: Path, result) -> None:
    """Every input primitive comes back with its vertex count, UV sets (per vertex), colours
    and material; materials and image bytes are the input's; input_pose reproduces the input."""
    from autorig.io.mesh import load_mesh

    look_in = load_mesh(src).look
    doc, _ = _glb(out / "rigged.glb")
    prims = _prims(doc)
    assert len(prims) == len(look_in.primitives)
    assert len(doc.j["materials"]) == len(look_in.materials) + any(p.material is None for p in look_in.primitives)
    for p_in, p_out in zip(look_in.primitives, prims):
        a = p_out["attributes"]
        assert doc.accessor(a["POSITION"]).shape == (p_in.num_vertices, 3)
        assert sorted(k for k in a if k.startswith("TEXCOORD_")) == [f"TEXCOORD_{s}" for s in sorted(p_in.uvs)]
        for s, uv in p_in.uvs.items():
            np.testing.assert_allclose(doc.accessor(a[f"TEXCOORD_{s}"]), uv, atol=1e-6)
        if p_in.colors is not None:
            np.testing.assert_allclose(doc.accessor(a["COLOR_0"]), p_in.colors, atol=1e-6)
        else:
            assert "COLOR_0" not in a
        if p_in.material is not None:
            assert doc.j["materials"][p_out["material"]]["name"] == (look_in.materials[p_in.material].name or "material")
        # Positions are the rig's T-pose rows of this primitive's vertices, in metres.
        np.testing.assert_allclose(doc.accessor(a["POSITION"]),
                                   result.unposed_verts[p_in.verts_index] * result.gltf_scale, atol=1e-4)
        n = doc.accessor(a["NORMAL"])
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
        np.testing.assert_array_equal(doc.accessor(p_out["indices"]).reshape(-1, 3), p_in.faces)
    assert _image_bytes(doc) == [im.data for im in look_in.images]
    # The chain back to the input pose is exact for every primitive's vertices.
    h = float(np.ptp(result.input_verts[:, 1]))
    assert np.abs(result.reposed_verts() - result.input_verts).max() < 1e-3 * h
    rep = _validator(out / "rigged.glb")
    if rep is not None:
        assert rep["numErrors"] == 0, rep["messages"][:10]


# ----------------------------------------------------------------------------- pure functions


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_bind_normals_invert_the_skin(seed):
    """A bind normal skinned by A^-T (normals' rule) and carried back is itself again."""
    from autorig.geometry.rotations import axis_angle_to_matrix
    from autorig.io.materials import bind_normals

    rng = np.random.default_rng(seed)
    J, n = 4, 30
    M = np.tile(np.eye(4), (J, 1, 1))
    M[:, :3, :3] = np.asarray(axis_angle_to_matrix(rng.normal(size=(J, 3)) * 0.6))
    M[:, :3, 3] = rng.normal(size=(J, 3))
    w = rng.dirichlet(np.ones(J) * 0.3, size=n)
    nb = rng.normal(size=(n, 3))
    nb /= np.linalg.norm(nb, axis=1, keepdims=True)
    A = np.einsum("vj,jab->vab", w, M[:, :3, :3])
    ok = np.abs(np.linalg.det(A)) > 0.2
    posed = np.einsum("vab,vb->va", np.linalg.inv(A).transpose(0, 2, 1), nb)
    posed /= np.linalg.norm(posed, axis=1, keepdims=True)
    back = bind_normals(posed, w, M)
    np.testing.assert_allclose(back[ok], nb[ok], atol=1e-8)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_split_corners_keeps_every_corner(seed):
    """Per-corner UVs become per-vertex ones without losing or mixing any corner."""
    from autorig.io.materials import split_corners

    rng = np.random.default_rng(seed)
    V, F = int(rng.integers(3, 20)), int(rng.integers(1, 30))
    tri_corner = np.arange(3 * F).reshape(F, 3)
    corner_vert = rng.integers(0, V, size=3 * F)
    uv = np.round(rng.random((3 * F, 2)) * 3) / 3  # few distinct values: shared corners
    groups = rng.integers(0, 3, size=F)
    out = split_corners(corner_vert, tri_corner, [uv], groups)
    assert [g for g, *_ in out] == sorted(set(groups.tolist()))
    for g, vidx, faces, (uvs,) in out:
        sel = np.flatnonzero(groups == g)
        assert faces.shape == (len(sel), 3)
        np.testing.assert_array_equal(vidx[faces], corner_vert[tri_corner[sel]])
        np.testing.assert_array_equal(uvs[faces], uv[tri_corner[sel]])
        key = np.concatenate([vidx[:, None], uvs], axis=1)
        assert len(np.unique(key, axis=0)) == len(vidx)  # no duplicate vertices


def test_images_glTF_cannot_hold_become_png():
    import io

    from PIL import Image as PILImage

    from _look_fixtures import png_bytes
    from autorig.io.materials import Image, gltf_image, image_mime

    png = png_bytes(8, 3)
    assert gltf_image(Image(png, image_mime(png))) == (png, "image/png")  # kept bit for bit
    buf = io.BytesIO()
    PILImage.open(io.BytesIO(png)).save(buf, format="BMP")
    bmp = buf.getvalue()
    assert image_mime(bmp) == "image/bmp"
    data, mime = gltf_image(Image(bmp, "image/bmp"))
    assert mime == "image/png" and image_mime(data) == "image/png"
    a = np.asarray(PILImage.open(io.BytesIO(data)).convert("RGB"))
    np.testing.assert_array_equal(a, np.asarray(PILImage.open(io.BytesIO(png)).convert("RGB")))
    with pytest.raises(ValueError, match="cannot convert"):
        gltf_image(Image(b"not an image", "image/x-tga", "broken"))


# ----------------------------------------------------------------------------- reading


def test_glb_look_is_read(tmp_path):
    from autorig.io.mesh import load_mesh

    parts, mats, images, _ = textured_parts(1500)
    src = write_textured_gltf(tmp_path / "c.glb", parts, mats, images)
    m = load_mesh(src)
    look = m.look
    look.check(len(m.verts))
    assert [p.num_vertices for p in look.primitives] == [len(p.verts) for p in parts]
    assert [p.mesh for p in look.primitives] == [0, 0, 1]
    for p_in, p in zip(parts, look.primitives):
        np.testing.assert_allclose(m.verts[p.verts_index], p_in.verts, atol=1e-6)
        assert sorted(p.uvs) == sorted(p_in.uvs)
        for s in p.uvs:
            np.testing.assert_allclose(p.uvs[s], p_in.uvs[s], atol=1e-6)
        assert p.material == p_in.material
    assert [x.name for x in look.materials] == ["Shirt", "Trousers", "Skin"]
    assert look.materials[0].normal_texture.texcoord == 1 and look.materials[0].normal_texture.scale == 0.5
    assert look.materials[1].alpha_mode == "MASK" and look.materials[1].alpha_cutoff == pytest.approx(0.3)
    assert [im.data for im in look.images] == [d for d, _ in images]
    assert [im.mime for im in look.images] == ["image/png", "image/png", "image/jpeg"]


def test_unskinned_node_transforms_match_trimesh(tmp_path):
    """Nested TRS and matrix nodes, a mirroring scale and an instanced mesh: the scene
    reader puts every vertex where trimesh (node transforms only) does, and a mirrored
    instance keeps its faces' outside out."""
    import trimesh

    from _look_fixtures import _Bin
    from autorig.geometry.rotations import axis_angle_to_matrix
    from autorig.io.mesh import load_mesh

    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    tf = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # outward
    b = _Bin()
    mesh = {"primitives": [{"attributes": {"POSITION": b.acc(tet, 5126, "VEC3", 34962, minmax=True)},
                            "indices": b.acc(tf.reshape(-1), 5125, "SCALAR", 34963)}]}
    R = np.eye(4)
    R[:3, :3] = np.asarray(axis_angle_to_matrix(np.array([0.3, -0.5, 0.2])))
    R[:3, 3] = (1.0, 2.0, -1.0)
    nodes = [{"translation": [0.5, 0, 0], "rotation": [0, 0.3826834, 0, 0.9238795], "scale": [2, 2, 2],
              "children": [1, 2], "mesh": 0},
             {"matrix": R.T.reshape(-1).tolist(), "mesh": 0},
             {"scale": [-1, 1, 1], "translation": [0, 3, 0], "mesh": 0}]
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": nodes, "meshes": [mesh],
           "accessors": b.accessors, "bufferViews": b.views,
           "buffers": [{"byteLength": len(b.blob), "uri": "t.bin"}]}
    (tmp_path / "t.bin").write_bytes(bytes(b.blob))
    (tmp_path / "t.gltf").write_text(json.dumps(doc))
    m = load_mesh(tmp_path / "t.gltf")
    sc = trimesh.load(str(tmp_path / "t.gltf"), process=False)
    ref = np.concatenate([trimesh.transform_points(sc.geometry[g].vertices, T)
                          for T, g in (sc.graph[n] for n in sc.graph.nodes_geometry)])
    assert _same_point_sets(m.verts, ref, 1e-6)
    for k in range(3):
        f = m.faces[4 * k: 4 * k + 4]
        assert trimesh.Trimesh(m.verts, f, process=False).volume > 0  # outward faces, mirrored one too


def test_gltf_with_external_buffer_and_images(tmp_path):
    from autorig.io.mesh import load_mesh

    parts, mats, images, _ = textured_parts(1500)
    src = write_textured_gltf(tmp_path / "c.gltf", parts, mats, images, binary=False, external_images=True)
    look = load_mesh(src).look
    assert [im.data for im in look.images] == [d for d, _ in images]
    (tmp_path / "tex2.jpg").unlink()  # a missing image: a warning, its texture dropped
    look = load_mesh(src).look
    assert len(look.images) == 2 and look.materials[2].emissive_texture is None
    assert any("missing" in w for w in look.warnings)


def test_skinned_zup_centimetre_mesh_is_read_as_the_scene_shows_it(tmp_path, pipeline):
    """Mixamo-style: mesh stored Z-up in cm, the 90-degree and 0.01 correction only on the
    armature; and an arm turned in the scene. The loader must pose it through the skin."""
    from autorig.geometry.rotations import axis_angle_to_matrix
    from autorig.io.mesh import load_mesh
    from autorig.skeleton import JOINT_INDEX, PARENTS

    parts, mats, images, c = textured_parts(1500, pose="tpose")
    bj = np.asarray(c.joints, dtype=np.float64)
    R = np.asarray(axis_angle_to_matrix(np.array([0.0, 0.0, -0.9])))  # LeftArm down 52 degrees
    src = write_textured_gltf(tmp_path / "mixamo.glb", parts, mats, images, zup_armature=True, bind_joints=bj,
                              pose_rot=R)
    stored_doc, _ = _glb(src)
    stored = np.concatenate([stored_doc.accessor(p["attributes"]["POSITION"]) for p in _prims(stored_doc)])
    assert np.ptp(stored[:, 2]) > 150  # the file really holds it Z-up in centimetres

    # Expected: each vertex bound to its nearest joint; LeftArm's subtree turned about it.
    sub = {JOINT_INDEX["LeftArm"]}
    for j in range(22):
        if PARENTS[j] in sub:
            sub.add(j)
    exp = []
    for p in parts:
        near = np.argmin(np.linalg.norm(p.verts[:, None] - bj[None], axis=2), axis=1)
        v = p.verts.copy()
        moved = np.isin(near, list(sub))
        piv = bj[JOINT_INDEX["LeftArm"]]
        v[moved] = (v[moved] - piv) @ R.T + piv
        exp.append(v)
    exp = np.concatenate(exp)
    m = load_mesh(src)
    np.testing.assert_allclose(m.verts, exp, atol=1e-4)
    assert m.up_axis == "Y"

    result = pipeline.run(src)
    h = float(np.ptp(exp[:, 1]))
    assert result.stats.height == pytest.approx(h, rel=1e-6)
    b = result.bind_joints
    head, hips = b[JOINT_INDEX["Head"]], b[JOINT_INDEX["Hips"]]
    feet = b[[JOINT_INDEX["LeftFoot"], JOINT_INDEX["RightFoot"]]]
    assert head[1] - hips[1] > 0.25 * h and hips[1] - feet[:, 1].max() > 0.25 * h  # upright
    assert 0.7 * h < np.ptp(result.unposed_verts[:, 1]) < 1.3 * h  # at the height a viewer shows


# ----------------------------------------------------------------------------- rigging


def test_rigged_glb_keeps_a_multi_primitive_textured_glb(tmp_path, pipeline):
    parts, mats, images, _ = textured_parts(1500)
    src = write_textured_gltf(tmp_path / "c.glb", parts, mats, images)
    result = rig(pipeline, src, tmp_path / "out")
    check_look_survives(src, tmp_path / "out", result)
    doc, _ = _glb(tmp_path / "out" / "rigged.glb")
    assert [len(m["primitives"]) for m in doc.j["meshes"]] == [2, 1]
    out_mats = {m["name"]: m for m in doc.j["materials"]}
    assert out_mats["Shirt"]["normalTexture"] == {"index": 1, "texCoord": 1, "scale": 0.5}
    assert out_mats["Trousers"]["alphaMode"] == "MASK" and out_mats["Trousers"]["doubleSided"] is True
    assert out_mats["Skin"]["emissiveFactor"] == pytest.approx([0.2, 0.1, 0.0])
    assert [im["mimeType"] for im in doc.j["images"]] == ["image/png", "image/png", "image/jpeg"]
    assert doc.j["samplers"][0]["wrapS"] == 33648
    # unposed.obj comes with its MTL and textures.
    out = tmp_path / "out"
    obj = (out / "unposed.obj").read_text()
    assert "mtllib unposed.mtl" in obj and obj.count("usemtl ") == 3
    assert obj.count("\nv ") == len(result.unposed_verts)
    mtl = (out / "unposed.mtl").read_text()
    assert "map_Kd textures/tex0.png" in mtl and "norm textures/tex1.png" in mtl
    assert (out / "textures" / "tex0.png").read_bytes() == images[0][0]
    assert (out / "textures" / "tex2.jpg").read_bytes() == images[2][0]
    report = json.loads((out / "report.json").read_text())
    assert report["look"] == {"meshes": 2, "primitives": 3, "uv_sets": 2, "colored_primitives": 1, "materials": 3,
                              "textures": 3, "images": 3}


def test_obj_with_mtl_and_texture(tmp_path, pipeline):
    import trimesh

    parts, mats, images, _ = textured_parts(1500)
    src = write_obj_mtl(tmp_path / "c.obj", parts, mats, images)
    result = rig(pipeline, src, tmp_path / "out")
    check_look_survives(src, tmp_path / "out", result)
    doc, _ = _glb(tmp_path / "out" / "rigged.glb")
    assert sorted(m["name"] for m in doc.j["materials"]) == ["Shirt", "Skin", "Trousers"]
    assert _image_bytes(doc) == [images[0][0]]
    # Each input UV, per vertex, in glTF orientation (trimesh orders the pieces by material).
    part_of = {mats[p.material]["name"]: p for p in parts}
    for prim in _prims(doc):
        p = part_of[doc.j["materials"][prim["material"]]["name"]]
        uv = doc.accessor(prim["attributes"]["TEXCOORD_0"])
        assert _same_point_sets(uv, p.uvs[0], 2e-6)
    # The unposed OBJ reads back with its texture through an ordinary reader.
    back = trimesh.load(str(tmp_path / "out" / "unposed.obj"), process=False)
    geoms = list(back.geometry.values()) if isinstance(back, trimesh.Scene) else [back]
    assert any(getattr(g.visual, "uv", None) is not None for g in geoms)


def test_obj_texture_in_another_format_and_a_broken_one(tmp_path, pipeline):
    import io

    from PIL import Image as PILImage

    from autorig.io.mesh import load_mesh

    parts, mats, images, _ = textured_parts(1500)
    src = write_obj_mtl(tmp_path / "c.obj", parts, mats, images)
    buf = io.BytesIO()
    PILImage.open(io.BytesIO(images[0][0])).save(buf, format="BMP")
    (tmp_path / "shirt.png").write_bytes(buf.getvalue())  # a BMP under the name the MTL gives
    look = load_mesh(src).look
    assert [im.mime for im in look.images] == ["image/png"]
    got = np.asarray(PILImage.open(io.BytesIO(look.images[0].data)).convert("RGB"))
    np.testing.assert_array_equal(got, np.asarray(PILImage.open(io.BytesIO(images[0][0])).convert("RGB")))
    (tmp_path / "shirt.png").write_bytes(b"garbage, not an image")
    result = rig(pipeline, src, tmp_path / "out", formats=("glb",))
    assert any("cannot be decoded" in w for w in result.warnings)
    doc, _ = _glb(tmp_path / "out" / "rigged.glb")
    assert len(_prims(doc)) == 3 and "images" not in doc.j


def test_textured_fbx(tmp_path, pipeline):
    from autorig.io.mesh import load_mesh

    look = load_mesh(FBX_FIXTURE).look
    assert [m.name for m in look.materials] == ["Shirt", "Trousers", "Skin"]
    shirt = look.materials[0]
    assert shirt.base_color_texture is not None and look.images[0].data[:8] == b"\x89PNG\r\n\x1a\n"
    parts, _, images, _ = textured_parts(800)
    assert look.images[0].data == images[0][0]  # the embedded texture, bit for bit
    by_mat = {p.material: p for p in look.primitives}
    assert sorted(by_mat) == [0, 1, 2]
    for part in parts:  # the UVs Blender was given, per vertex
        assert _same_point_sets(by_mat[part.material].uvs[0], part.uvs[0], 1e-6)
    result = rig(pipeline, FBX_FIXTURE, tmp_path / "out")
    check_look_survives(FBX_FIXTURE, tmp_path / "out", result)


def test_fbx_texture_beside_the_file(tmp_path):
    """An FBX that names its texture file instead of embedding it: read from beside the file."""
    bpy_fixture = HERE / "data" / "textured_parts_external.fbx"
    from autorig.io.mesh import load_mesh

    src = tmp_path / "ext.fbx"
    src.write_bytes(bpy_fixture.read_bytes())
    look = load_mesh(src).look
    assert not look.images and any("neither embedded nor beside" in w for w in look.warnings)
    parts, _, images, _ = textured_parts(800)
    (tmp_path / "shirt.png").write_bytes(images[0][0])
    look = load_mesh(src).look
    assert [im.data for im in look.images] == [images[0][0]]
    assert look.materials[0].base_color_texture is not None


def test_plain_input_keeps_the_default_material(tmp_path, pipeline):
    from _rig_helpers import humanoid, write_obj

    c = humanoid("walk", n=1500)
    src = write_obj(tmp_path / "plain.obj", c.verts, c.faces)
    rig(pipeline, src, tmp_path / "out")
    doc, _ = _glb(tmp_path / "out" / "rigged.glb")
    assert len(_prims(doc)) == 1
    assert [m["name"] for m in doc.j["materials"]] == ["default"]
    assert sorted(_prims(doc)[0]["attributes"]) == ["JOINTS_0", "NORMAL", "POSITION", "WEIGHTS_0"]
    assert not (tmp_path / "out" / "unposed.mtl").exists()


# ----------------------------------------------------------------------------- real characters


@pytest.mark.shared
@pytest.mark.parametrize("rel,prims,mats,imgs", [
    ("kaykit_adventurers/Knight.glb", 15, 1, 1),
    ("quaternius_ultimate_modular_women_glb/Casual.glb", 9, 7, 0),
])
def test_real_textured_characters(shared_data, tmp_path, pipeline, rel, prims, mats, imgs):
    src = shared_data / "characters" / rel
    result = rig(pipeline, src, tmp_path / "out", formats=("glb",))
    check_look_survives(src, tmp_path / "out", result)
    doc, _ = _glb(tmp_path / "out" / "rigged.glb")
    assert len(_prims(doc)) == prims
    assert len(doc.j["materials"]) == mats
    assert len(doc.j.get("images", [])) == imgs
