"""Write tests/data/textured_parts.fbx and textured_parts_external.fbx with Blender.

Run with bpy importable (``pip install -e ".[fbx]"``): ``python tests/data/make_textured_fbx.py``.
The character is tests/_look_fixtures.textured_parts(800): the legs and torso in one
object "Body" (materials Shirt, Trousers), the head in "Head" (Skin); the shirt has the
fixture's first PNG as its base-colour texture. ``textured_parts.fbx`` embeds it;
``textured_parts_external.fbx`` only names ``shirt.png`` (path stripped), for the
test that finds a texture beside the file.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parents[1]))


def build(bpy, parts, mats, png: Path) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bmats = []
    for m in mats:
        bm = bpy.data.materials.new(m["name"])
        bm.use_nodes = True
        bsdf = bm.node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Base Color"].default_value = m["pbrMetallicRoughness"]["baseColorFactor"]
        if "baseColorTexture" in m["pbrMetallicRoughness"]:
            img = bpy.data.images.load(str(png))
            node = bm.node_tree.nodes.new("ShaderNodeTexImage")
            node.image = img
            bm.node_tree.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
        bmats.append(bm)
    for name, plist in (("Body", [parts[0], parts[1]]), ("Head", [parts[2]])):
        V, F, UV, MI, off = [], [], [], [], 0
        for p in plist:
            V.append(p.verts)
            F.append(p.faces + off)
            UV.append(p.uvs[0])
            MI.append(np.full(len(p.faces), p.material))
            off += len(p.verts)
        V, F, UV, MI = (np.concatenate(x) for x in (V, F, UV, MI))
        me = bpy.data.meshes.new(name)
        me.from_pydata([(x, -z, y) for x, y, z in V], [], [tuple(int(i) for i in f) for f in F])  # Z up
        uvl = me.uv_layers.new(name="UVMap")
        lv = np.array([lp.vertex_index for lp in me.loops])
        uvl.data.foreach_set("uv", np.stack([UV[lv, 0], 1.0 - UV[lv, 1]], 1).reshape(-1))
        used = sorted(set(MI.tolist()))
        for u in used:
            me.materials.append(bmats[u])
        me.polygons.foreach_set("material_index", np.array([used.index(m) for m in MI]))
        ob = bpy.data.objects.new(name, me)
        bpy.context.scene.collection.objects.link(ob)


def main() -> None:
    import bpy

    from _look_fixtures import textured_parts

    parts, mats, images, _ = textured_parts(800)
    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "shirt.png"
        png.write_bytes(images[0][0])
        build(bpy, parts, mats, png)
        bpy.ops.export_scene.fbx(filepath=str(HERE / "textured_parts.fbx"), path_mode="COPY", embed_textures=True)
        build(bpy, parts, mats, png)
        bpy.ops.export_scene.fbx(filepath=str(HERE / "textured_parts_external.fbx"), path_mode="STRIP",
                                 embed_textures=False)


if __name__ == "__main__":
    main()
