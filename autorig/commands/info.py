"""``autorig info FILE``: what a mesh, rigged character or BVH file holds, and how its
joints map onto the 22."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from autorig.errors import InputError

SUPPORTED = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf", ".fbx", ".bvh")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "info",
        help="describe a mesh, rigged character or BVH file",
        description="Print vertices, faces, connected components, bounding box and up axis; for rigged "
        "files and BVH also every joint and what it maps to among the 22, the missing joints and the clips.",
    )
    p.add_argument("file", help="OBJ, PLY, STL, OFF, GLB, glTF, FBX or BVH")
    p.add_argument("--map", dest="joint_map", metavar="YAML", help="joint name map {source: target or null}")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def _mapping(names, parents, jmap) -> dict:
    from autorig.skeleton import JOINT_NAMES

    rows = []
    for s, n in enumerate(names):
        t = int(jmap.target_of[s])
        is_source = t >= 0 and int(jmap.source_of[t]) == s
        rows.append({"joint": n, "parent": names[parents[s]] if parents[s] >= 0 else None,
                     "maps_to": JOINT_NAMES[t] if is_source else None,
                     "folds_into": None if is_source or t < 0 else JOINT_NAMES[t]})
    return {
        "joints": rows,
        "matched": [JOINT_NAMES[t] for t in range(len(JOINT_NAMES)) if jmap.source_of[t] >= 0],
        "missing": list(jmap.missing),
        "interpolated": list(jmap.interpolated),
    }


def _mesh_part(verts, faces, up_axis) -> dict:
    from autorig.io.mesh import connected_components, guess_up_axis

    lo, hi = verts.min(axis=0), verts.max(axis=0)
    return {
        "vertices": int(len(verts)),
        "faces": int(len(faces)),
        "connected_components": connected_components(verts, faces),
        "bbox_min": [float(x) for x in lo],
        "bbox_max": [float(x) for x in hi],
        "bbox_size": [float(x) for x in hi - lo],
        "up_axis": up_axis,
        "up_axis_guess": guess_up_axis(verts, faces),
    }


def describe(path: str | Path, user_map: dict | None = None) -> dict:
    """Everything ``autorig info`` reports, as a JSON-ready dict. Raises InputError."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a file")
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED:
        raise InputError(
            f"{path}: unsupported file type {suffix or '(no extension)'!r}; expected one of "
            + ", ".join(s[1:].upper() for s in SUPPORTED)
        )
    from autorig.skeleton import match_skeleton

    out: dict = {"file": str(path), "format": suffix[1:].upper()}
    if suffix == ".bvh":
        from autorig.io.bvh import read_bvh

        m = read_bvh(path)
        jmap = match_skeleton(m.names, m.parents, user_map)
        _, pos = m.global_transforms()
        lo, hi = pos.reshape(-1, 3).min(0), pos.reshape(-1, 3).max(0)
        out.update({
            "kind": "motion",
            "num_joints": m.num_joints,
            "frames": m.num_frames,
            "fps": m.fps,
            "duration_s": m.num_frames * m.frame_time,
            "position_channels_on": [n for n, h in zip(m.names, m.has_position) if h],
            "joint_bbox_min": [float(x) for x in lo],
            "joint_bbox_max": [float(x) for x in hi],
            **_mapping(m.names, m.parents, jmap),
        })
        return out

    from autorig.io.mesh import load_mesh

    mesh = load_mesh(path)
    out.update({"kind": "mesh", **_mesh_part(mesh.verts, mesh.faces, mesh.up_axis)})
    # What `autorig rig` does with the unit: glTF outputs are scaled to metres.
    out["unit_meters"] = mesh.unit_meters
    out["gltf_scale"] = float(mesh.unit_meters) if mesh.unit_meters else 1.0
    if suffix in (".fbx", ".glb", ".gltf"):
        from autorig.io.character import load_rigged

        try:
            rig = load_rigged(path)
        except InputError as e:
            msg = str(e)
            if "no skeleton" in msg or "no skin" in msg or "no mesh bound" in msg or "no skinned" in msg:
                out["rig"] = None  # a static mesh in a rig-capable format
                return out
            raise
        jmap = rig.joint_map(user_map)
        out["kind"] = "rigged"
        out["rig"] = {
            "num_joints": rig.num_joints,
            "skinned_vertices": int(len(rig.rest_verts)),
            "max_influences": int((rig.weights > 0).sum(axis=1).max()),
            "unweighted_vertices": rig.unweighted,
            "dropped_meshes": rig.dropped_meshes,
            "rigid_meshes": rig.rigid_meshes,
            "bind_height": rig.height(),
            **_mapping(rig.joint_names, rig.parents, jmap),
            "clips": [{"name": c.name, "frames": c.num_frames, "fps": c.fps,
                       "duration_s": (c.num_frames - 1) / c.fps if c.fps else 0.0} for c in rig.clips],
        }
    return out


_UNIT_NAMES = {1.0: "metre", 0.01: "centimetre", 0.001: "millimetre", 0.0254: "inch", 0.3048: "foot"}


def _fmt_vec(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def _print_mapping(d: dict, w) -> None:
    print(f"joints ({len(d['joints'])}), source -> one of the 22:", file=w)
    width = max((len(r["joint"]) for r in d["joints"]), default=4)
    for r in d["joints"]:
        if r["maps_to"]:
            tgt = r["maps_to"]
        elif r["folds_into"]:
            tgt = f"(folds into {r['folds_into']})"
        else:
            tgt = "(unmapped)"
        print(f"  {r['joint']:<{width}}  -> {tgt}", file=w)
    print(f"matched: {len(d['matched'])} of 22", file=w)
    print("missing: " + (", ".join(d["missing"]) if d["missing"] else "none"), file=w)
    if d["interpolated"]:
        print("interpolated: " + ", ".join(d["interpolated"]) + " (halfway between parent and child)", file=w)


def print_report(info: dict, w=None) -> None:
    w = w or sys.stdout
    print(f"file: {info['file']}", file=w)
    print(f"format: {info['format']}", file=w)
    if info["kind"] == "motion":
        print(f"frames: {info['frames']} at {info['fps']:.6g} fps ({info['duration_s']:.3f} s)", file=w)
        print(f"position channels on: {', '.join(info['position_channels_on']) or 'none'}", file=w)
        print(f"joint extent over the clip: min {_fmt_vec(info['joint_bbox_min'])} max {_fmt_vec(info['joint_bbox_max'])}",
              file=w)
        _print_mapping(info, w)
        return
    print(f"vertices: {info['vertices']}", file=w)
    print(f"faces: {info['faces']}", file=w)
    print(f"connected components: {info['connected_components']}", file=w)
    print(f"bounding box: min {_fmt_vec(info['bbox_min'])} max {_fmt_vec(info['bbox_max'])} "
          f"size {_fmt_vec(info['bbox_size'])}", file=w)
    print(f"up axis: {info['up_axis']} (from the file); guessed from the shape: {info['up_axis_guess']}", file=w)
    if "unit_meters" in info:
        u = info["unit_meters"]
        unit = (f"{_UNIT_NAMES.get(round(u, 9), f'{u:.6g} m')} ({u:.6g} m per unit)" if u else
                "not stated by the format (taken as metres)")
        print(f"unit: {unit}; glTF outputs scaled by {info['gltf_scale']:.6g} to metres", file=w)
    rig = info.get("rig")
    if rig is None:
        if info["format"] in ("FBX", "GLB", "GLTF"):
            print("rig: none (static mesh)", file=w)
        return
    print(f"rig: {rig['num_joints']} joints, {rig['skinned_vertices']} skinned vertices, "
          f"up to {rig['max_influences']} influences per vertex, bind height {rig['bind_height']:.4g}", file=w)
    if rig["unweighted_vertices"]:
        print(f"  {rig['unweighted_vertices']} vertices had no weight (bound to their mesh's joint)", file=w)
    if rig.get("rigid_meshes"):
        print(f"  unskinned meshes kept rigid on their body joint: {', '.join(rig['rigid_meshes'])}", file=w)
    if rig["dropped_meshes"]:
        print(f"  unskinned meshes left out (on a prop socket or no joint): {', '.join(rig['dropped_meshes'])}",
              file=w)
    _print_mapping(rig, w)
    print(f"clips: {len(rig['clips'])}", file=w)
    for c in rig["clips"]:
        print(f"  {c['name']}: {c['frames']} frames at {c['fps']:.6g} fps ({c['duration_s']:.3f} s)", file=w)


def run(args) -> int:
    user_map = None
    if getattr(args, "joint_map", None):
        from autorig.skeleton import load_name_map

        user_map = load_name_map(args.joint_map)
    info = describe(args.file, user_map)
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        print_report(info)
    return 0
