"""Child process that runs one task in Blender (``bpy``) and writes a JSON answer.

Usage: ``python -m autorig.io._blender_worker REQUEST.json``; the request holds ``task``
and ``out``. Tasks:

- ``glb_to_fbx`` (``glb``, ``fbx``, ``unit_meters``): import with Blender's glTF importer
  (the GLB in file units), export with its FBX exporter in the unit ``unit_meters`` names
  (armature and meshes, no leaf bones, textures embedded, one take per NLA strip, i.e. per
  glTF animation, named as the animation).
- ``inspect`` (``path``, ``frames``, ``action``): import a GLB/glTF/FBX with Blender's
  importer and report bones, meshes, UV layers, materials, images, actions and the
  armature-deformed vertices at the given frames (see
  :func:`autorig.io.fbx_export.inspect_in_blender`).

A failure writes its one-line reason to ``OUT.err`` and exits non-zero; the process
always leaves through ``os._exit`` so Blender's teardown cannot crash it afterwards.
"""
from __future__ import annotations

import json
import os
import sys
import traceback


def _reset(bpy) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _import(bpy, path: str) -> None:
    low = path.lower()
    if low.endswith((".glb", ".gltf")):
        bpy.ops.import_scene.gltf(filepath=path)
    elif low.endswith(".fbx"):
        bpy.ops.import_scene.fbx(filepath=path, use_anim=True)
    else:
        raise ValueError(f"cannot import {path}")


def _armature(bpy):
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    return arms[0] if arms else None


def _drop_bone_shapes(bpy, arm) -> None:
    """Delete the meshes the glTF importer made to draw bones (not part of the character)."""
    shapes = {pb.custom_shape for pb in arm.pose.bones if pb.custom_shape is not None}
    for pb in arm.pose.bones:
        pb.custom_shape = None
    for o in shapes:
        bpy.data.objects.remove(o, do_unlink=True)


def _meshes(bpy, arm) -> list:
    shapes = {pb.custom_shape for pb in arm.pose.bones} if arm is not None else set()
    return [o for o in bpy.data.objects if o.type == "MESH" and o not in shapes]


def _upstream_image(link):
    """The first Image Texture node feeding a link (breadth first), or None."""
    seen, todo = set(), [link.from_node]
    while todo:
        n = todo.pop(0)
        if n.as_pointer() in seen:
            continue
        seen.add(n.as_pointer())
        if n.type == "TEX_IMAGE" and n.image is not None:
            return n
        for inp in n.inputs:
            todo += [lk.from_node for lk in inp.links]
    return None


def _direct_textures(bpy) -> int:
    """Link each texture straight into its Principled BSDF socket.

    The glTF importer multiplies a base-colour or emissive texture by its factor (and by
    the vertex colours) through Mix nodes; Blender's FBX exporter only recognises an
    image wired directly to the socket and would drop the texture. FBX viewers show a
    diffuse map as it is, so the texture alone is what the FBX should carry.
    """
    changed = 0
    for mat in bpy.data.materials:
        if not mat.use_nodes or mat.node_tree is None:
            continue
        tree = mat.node_tree
        for node in [n for n in tree.nodes if n.type == "BSDF_PRINCIPLED"]:
            for name, out in (("Base Color", "Color"), ("Emission Color", "Color"), ("Alpha", "Alpha")):
                sock = node.inputs.get(name)
                if sock is None or not sock.links or sock.links[0].from_node.type == "TEX_IMAGE":
                    continue
                img = _upstream_image(sock.links[0])
                if img is not None:
                    tree.links.new(img.outputs[out], sock)
                    changed += 1
    return changed


def glb_to_fbx(bpy, req: dict) -> dict:
    _reset(bpy)
    _import(bpy, req["glb"])
    arm = _armature(bpy)
    if arm is None:
        raise ValueError("the GLB has no armature")
    _drop_bone_shapes(bpy, arm)
    _direct_textures(bpy)
    arm.name = "Armature"
    arm.data.name = "Armature"
    sc = bpy.context.scene
    take = None
    ad = arm.animation_data
    acts = list(bpy.data.actions)
    if ad is not None and acts:
        # One take, exported from the scene timeline and named after the scene: Blender's
        # per-action takes would be called "Armature|<clip>", and its NLA-strip takes are
        # dropped for a clip this short.
        act = next((a for a in acts if a.name == req.get("take")), acts[0])
        for t in ad.nla_tracks:
            t.mute = True
        ad.action = act
        slots = getattr(act, "slots", None)
        if slots and getattr(ad, "action_slot", None) is None:
            ad.action_slot = slots[0]
        lo, hi = (int(round(x)) for x in act.frame_range)
        sc.frame_start, sc.frame_end = lo, max(hi, lo + 1)
        sc.name = take = req.get("take") or act.name
    sc.frame_set(sc.frame_start)
    # The GLB is in the input's file units. With the scene's unit scale set to the input's
    # metres per unit, FBX_SCALE_UNITS makes the exporter write that unit (UnitScaleFactor =
    # 100 * scale_length: 1 for centimetres) and the coordinates unscaled, so the FBX keeps the
    # input's unit (Blender's default, FBX_SCALE_NONE, always writes centimetres).
    sc.unit_settings.system = "METRIC"
    sc.unit_settings.scale_length = float(req.get("unit_meters") or 1.0)
    bpy.ops.export_scene.fbx(
        filepath=req["fbx"], object_types={"ARMATURE", "MESH"}, use_mesh_modifiers=False,
        add_leaf_bones=False, apply_scale_options="FBX_SCALE_UNITS", bake_anim=take is not None,
        bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False, bake_anim_force_startend_keying=True, path_mode="COPY",
        embed_textures=True, axis_forward="-Z", axis_up="Y")
    return {"bones": [b.name for b in arm.data.bones],
            "meshes": [o.name for o in bpy.data.objects if o.type == "MESH"],
            "takes": [take] if take else []}


def _find_action(bpy, name: str | None):
    if not name:
        return None
    acts = list(bpy.data.actions)
    for a in acts:
        if a.name == name:
            return a
    for a in acts:  # the FBX importer names them ARMATURE|TAKE
        if a.name.split("|")[-1] == name:
            return a
    return None


def inspect(bpy, req: dict) -> dict:
    _reset(bpy)
    _import(bpy, req["path"])
    arm = _armature(bpy)
    meshes = _meshes(bpy, arm)
    out = {
        "bones": [b.name for b in arm.data.bones] if arm else [],
        "meshes": [{"name": o.name, "vertices": len(o.data.vertices), "uv_layers": [u.name for u in o.data.uv_layers],
                    "materials": [m.name for m in o.data.materials if m is not None],
                    "armature_modifier": any(md.type == "ARMATURE" for md in o.modifiers)} for o in meshes],
        "materials": [m.name for m in bpy.data.materials],
        "images": [{"name": i.name, "packed_bytes": (i.packed_file.size if i.packed_file else 0),
                    "size": list(i.size)} for i in bpy.data.images],
        "actions": [{"name": a.name, "frame_range": [float(x) for x in a.frame_range]} for a in bpy.data.actions],
        "fps": bpy.context.scene.render.fps / bpy.context.scene.render.fps_base,
    }
    act = _find_action(bpy, req.get("action"))
    if req.get("action") and act is None:
        raise ValueError(f"no action {req['action']!r} (have {', '.join(a.name for a in bpy.data.actions)})")
    if arm is not None and act is not None:
        if arm.animation_data is None:
            arm.animation_data_create()
        for t in list(arm.animation_data.nla_tracks):  # only the chosen clip plays
            t.mute = True
        arm.animation_data.action = act
        slots = getattr(act, "slots", None)
        if slots and getattr(arm.animation_data, "action_slot", None) is None:
            arm.animation_data.action_slot = slots[0]
    frames = []
    start = float(act.frame_range[0]) if act is not None else 0.0
    for f in req.get("frames", []):
        f = start + float(f)
        bpy.context.scene.frame_set(int(f), subframe=f - int(f))
        dg = bpy.context.evaluated_depsgraph_get()
        pts = []
        for o in meshes:
            oe = o.evaluated_get(dg)
            me = oe.to_mesh()
            mw = oe.matrix_world
            for v in me.vertices:
                w = mw @ v.co
                pts.append([w.x, w.z, -w.y])  # Blender Z up -> Y up
            oe.to_mesh_clear()
        frames.append(pts)
    out["deformed"] = frames
    return out


def main(argv: list[str]) -> None:
    req = json.loads(open(argv[0]).read())
    try:
        import bpy

        task = {"glb_to_fbx": glb_to_fbx, "inspect": inspect}[req["task"]]
        ans = task(bpy, req)
        tmp = req["out"] + ".part"
        with open(tmp, "w") as fh:
            json.dump(ans, fh)
        os.replace(tmp, req["out"])
    except Exception as e:  # reported to the parent as one line
        msg = " ".join(f"{type(e).__name__}: {e}".split()) or "unknown Blender error"
        with open(req["out"] + ".err", "w") as fh:
            fh.write(msg + "\n" + traceback.format_exc())
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(2)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main(sys.argv[1:])
