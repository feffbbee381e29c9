"""``autorig animate RIGGED.glb MOTION.bvh -o animated.glb``: put a BVH clip on a rig.

The rig is any skinned GLB/FBX the loader maps onto the 22 joints (``autorig rig``'s
rigged.glb maps exactly). The clip is retargeted with :mod:`autorig.data.retarget`
(CMU, Daz-style, Mixamo, or any rig the name matcher understands: rest-pose-relative
transfer of global rotations, root motion scaled by leg length), then written as a
glTF animation on the rig's own T-pose mesh and weights. ``--preview strip.png``
renders evenly spaced frames of the skinned result.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "animate", help="retarget a BVH clip onto a rigged character and write an animated GLB",
        description="Retarget a BVH motion (CMU, Daz, Mixamo, ...) onto a rigged character "
                    "(e.g. autorig rig's rigged.glb) and write an animated GLB.")
    p.add_argument("rigged", metavar="RIGGED", help="rigged character (.glb/.gltf/.fbx)")
    p.add_argument("motion", metavar="MOTION.bvh", help="BVH clip")
    p.add_argument("-o", "--output", required=True, metavar="OUT.glb", help="animated GLB to write (atomically)")
    p.add_argument("--preview", metavar="STRIP.png", default=None, help="also render a strip of frames to PNG")
    p.add_argument("--frames", type=int, default=8, help="frames in the preview strip (default: 8)")
    p.add_argument("--start", type=int, default=0, help="first BVH frame to use (default: 0)")
    p.add_argument("--end", type=int, default=None, help="one past the last BVH frame (default: all)")
    p.add_argument("--stride", type=int, default=1, help="use every n-th frame (default: 1)")
    p.add_argument("--joint-map", default=None, metavar="YAML",
                   help="YAML {source joint: target joint or null} overriding the BVH name matcher")
    p.add_argument("--clip-name", default=None, help="animation name in the GLB (default: the BVH file name)")
    return p


def run(args) -> int:
    from autorig.errors import AutorigError, UsageError

    try:
        if args.stride < 1 or args.frames < 1:
            raise UsageError("--stride and --frames must be at least 1")
        if Path(args.output).suffix.lower() != ".glb":
            raise UsageError(f"-o {args.output}: the output must be a .glb file")
        if args.preview and Path(args.preview).suffix.lower() != ".png":
            raise UsageError(f"--preview {args.preview}: the preview must be a .png file")
        info = animate(args.rigged, args.motion, args.output, preview=args.preview, n_preview=args.frames,
                       start=args.start, end=args.end, stride=args.stride, joint_map=args.joint_map,
                       clip_name=args.clip_name)
    except UsageError as e:
        print(f"autorig animate: error: {e}", file=sys.stderr)
        return 2
    except (AutorigError, OSError, ValueError) as e:
        code = getattr(e, "exit_code", 1)
        print(f"autorig: error: {' '.join(str(e).split()) or type(e).__name__}", file=sys.stderr)
        return int(code)
    for w in info["warnings"]:
        print(f"autorig: warning: {w}", file=sys.stderr)
    print(f"animated {info['rig']} with {info['motion']}: {info['frames']} frames at {info['fps']:.1f} fps")
    print("wrote " + ", ".join(info["written"]))
    print("time: " + ", ".join(f"{k} {v:.2f}s" for k, v in info["timings"].items()))
    print(f"view it: {_view_line(Path(args.output))}")
    return 0


def _view_line(output: Path) -> str:
    """The ``autorig view`` command for an animated GLB: its folder when the rig is there too
    (the viewer then offers this clip beside ``input_pose``), else the file itself."""
    from autorig.commands.view import view_command
    from autorig.viewer.server import MAIN_MODEL

    folder = output.parent
    return view_command(folder if (folder / MAIN_MODEL).is_file() else output)


def _load_rig(path: Path):
    from autorig.errors import InputError
    from autorig.io.character import load_rigged
    from autorig.errors import UnreadableInputError

    if not path.is_file():
        raise UnreadableInputError(f"{path}: no such file")
    try:
        rig = load_rigged(path, anim=False)
    except TypeError:
        rig = load_rigged(path)
    except InputError:
        raise
    except (OSError, ValueError, KeyError, IndexError, RuntimeError) as e:
        raise UnreadableInputError(f"{path}: cannot read the rig ({type(e).__name__}: {e})") from None
    c22 = rig.to_22()
    missing = [n for n in c22.missing]
    if len(missing) > 6 or "Hips" in missing:
        raise InputError(f"{path}: the rig does not map onto the 22-joint skeleton (missing {', '.join(missing)})")
    return c22, float(getattr(rig, "unit_meters", 1.0) or 1.0)


def animate(rigged, motion, output, preview=None, n_preview: int = 8, start: int = 0, end: int | None = None,
            stride: int = 1, joint_map=None, clip_name: str | None = None) -> dict:
    """Retarget ``motion`` onto ``rigged`` and write ``output`` (and ``preview``). Returns a summary."""
    from autorig.data.retarget import retarget_motion
    from autorig.errors import InputError
    from autorig.io.bvh import read_bvh
    from autorig.errors import UnreadableInputError
    from autorig.io.atomic import atomic_output_file

    t: dict[str, float] = {}
    warnings: list[str] = []
    rigged, motion, output = Path(rigged), Path(motion), Path(output)
    t0 = time.perf_counter()
    c22, unit = _load_rig(rigged)
    t["load rig"] = time.perf_counter() - t0
    if c22.missing:
        warnings.append(f"the rig has no {', '.join(c22.missing)}; those joints follow their parents")
    t0 = time.perf_counter()
    if not motion.is_file():
        raise UnreadableInputError(f"{motion}: no such file")
    mot = read_bvh(motion)
    T = mot.num_frames
    sl = slice(max(0, int(start)), None if end is None else int(end), int(stride))
    frames = np.arange(T)[sl]
    if len(frames) == 0:
        raise InputError(f"{motion}: no frames in --start {start} --end {end} (the clip has {T})")
    t["read bvh"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    kw = {}
    if joint_map:
        from autorig.skeleton import load_name_map

        kw["user_map"] = load_name_map(joint_map)
    rest = np.asarray(c22.rest_joints, dtype=np.float64)
    if np.isnan(rest).any():
        rest = _fill_nan_joints(rest)
    rm = retarget_motion(_sliced_motion(mot, sl), rest, **kw)
    t["retarget"] = time.perf_counter() - t0
    fps = 1.0 / (float(mot.frame_time) * stride) if mot.frame_time else 30.0
    t0 = time.perf_counter()
    from autorig.io.gltf import write_rigged_glb

    # glTF is in metres: a centimetre rig is written scaled in its data (as `autorig rig` does).
    anim = {"name": clip_name or motion.stem, "times": np.arange(len(frames)) / fps,
            "local_rot": rm.local_rot, "root_pos": rm.root_pos * unit}
    from autorig.io.look_readers import look_of_rig

    # A rig whose file shows its T-pose (autorig rig's rigged.glb) keeps its look.
    look = look_of_rig(rigged, c22.rest_verts)
    normals = [p.normals for p in look.primitives] if look is not None else None
    with atomic_output_file(output) as tmp:
        write_rigged_glb(tmp, c22.rest_verts * unit, c22.faces, c22.weights, rest * unit, animations=[anim], look=look,
                         normals=normals if normals and all(n is not None for n in normals) else None)
    t["write glb"] = time.perf_counter() - t0
    written = [str(output)]
    if preview:
        t0 = time.perf_counter()
        render_animation_strip(preview, c22.rest_verts, c22.faces, c22.weights, rest, rm.global_rot,
                               rm.joints(), n_preview, labels_from=frames, title=f"{motion.name} on {rigged.name}")
        t["preview"] = time.perf_counter() - t0
        written.append(str(preview))
    return {"rig": str(rigged), "motion": str(motion), "frames": int(len(frames)), "fps": fps, "written": written,
            "timings": t, "warnings": warnings}


def _sliced_motion(mot, sl: slice):
    import dataclasses

    return dataclasses.replace(mot, rotations=mot.rotations[sl], translations=mot.translations[sl],
                               frame_time=float(mot.frame_time) * (sl.step or 1))


def _fill_nan_joints(rest: np.ndarray) -> np.ndarray:
    """Missing joints (NaN) sit on their parent, so they add no bone."""
    from autorig.skeleton import TOPO_ORDER, PARENTS

    out = rest.copy()
    for j in TOPO_ORDER:
        if np.isnan(out[j]).any():
            out[j] = out[PARENTS[j]] if PARENTS[j] >= 0 else np.nanmean(rest, axis=0)
    return out


def render_animation_strip(path, rest_verts, faces, weights, rest_joints, global_rot, joints, n: int = 8,
                           labels_from=None, title: str | None = None) -> Path:
    """Skin ``n`` evenly spaced frames with LBS and draw them side by side."""
    from autorig.geometry.kinematics import lbs, lbs_matrices
    from autorig.io.atomic import atomic_output_file
    from autorig.render import render_strip

    T = len(global_rot)
    idx = np.unique(np.linspace(0, T - 1, min(n, T)).round().astype(int))
    frames = [np.asarray(lbs(rest_verts, weights, lbs_matrices(global_rot[i], joints[i], rest_joints)))
              for i in idx]
    labels = [f"frame {int(labels_from[i]) if labels_from is not None else int(i)}" for i in idx]
    with atomic_output_file(path) as tmp:
        render_strip(tmp, frames, faces, [joints[i] for i in idx], labels=labels, title=title)
    return Path(path)
