"""``autorig rig INPUT -o OUTDIR``: rig a posed character and write it out.

Outputs (``--format`` picks a subset; all by default):

==============  ==============================================================
rigged.glb      T-pose mesh, 22 Mixamo-named joints, inverse bind matrices,
                skin weights, and an animation ``input_pose`` that puts it back
                in the input pose
unposed.obj     the T-pose mesh
skeleton.bvh    the bind skeleton, with the input pose as its one frame
weights.npz     weights (V, 22) and the skeleton (names, parents, bind/posed joints, rotations)
rig.txt         RigNet rig format (joints, hierarchy, per-vertex skin)
preview.png     input + predicted skeleton, unposed front and side, weight colours
report.json     mesh stats, per-stage timings, warnings, outputs
==============  ==============================================================

Everything is in file units with Y up (see :mod:`autorig.pipeline`). The output
folder is written atomically. Exit codes: :data:`autorig.pipeline.EXIT_CODES`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

FORMATS = ("glb", "obj", "bvh", "npz", "rig", "png", "json", "fbx")
#: What ``--format`` defaults to: everything but FBX, which needs the optional ``fbx`` extra.
DEFAULT_FORMATS = tuple(f for f in FORMATS if f != "fbx")
FILENAMES = {"glb": "rigged.glb", "obj": "unposed.obj", "bvh": "skeleton.bvh", "npz": "weights.npz",
             "rig": "rig.txt", "png": "preview.png", "json": "report.json", "fbx": "rigged.fbx"}


def _epilog() -> str:
    from autorig.pipeline import EXIT_CODES

    return "exit codes:\n" + "\n".join(f"  {k}  {v}" for k, v in EXIT_CODES.items())


def add_common_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--up-axis", default=None, choices=["X", "Y", "Z", "-X", "-Y", "-Z", "x", "y", "z", "-x", "-y", "-z"],
                   help="the input's up axis (default: what the file says, else Y)")
    p.add_argument("--device", default="cpu", help="torch device for the networks (default: cpu)")
    p.add_argument("--max-vertices", type=int, default=8000,
                   help="run the networks on a decimated copy above this many vertices (default: 8000)")
    p.add_argument("--weights", default=None, metavar="PATH",
                   help="folder with jointnet.pt, rotnet.pt, skinnet.pt and optionally facingnet.pt "
                        "(default: the shipped weights)")
    p.add_argument("--threads", type=int, default=None,
                   help="CPU threads for the networks (default: all cores but one, at least 1: the networks are "
                        "small, and on a busy machine torch's thread pool costs more than it gains)")
    p.add_argument("--resolution", type=int, default=None, help=argparse.SUPPRESS)


def thread_count(args) -> int:
    """torch intra-op threads from ``--threads`` (default: cores - 1, at least 1).

    Measured on the 2-core development machine under load: the 8K-vertex rig took
    0.73 s with 1 thread and 2.99 s with torch's default of 2. The count is applied
    by the pipeline when it loads the networks, so bad inputs fail before torch loads.
    """
    import os

    n = getattr(args, "threads", None)
    if n is not None and n < 1:
        raise UsageError(f"--threads must be at least 1, got {n}")
    return int(n) if n is not None else max(1, (os.cpu_count() or 1) - 1)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "rig", help="rig a posed character mesh (OBJ/PLY/STL/OFF/GLB/glTF/FBX)",
        description="Rig a bipedal character in any pose: predict a 22-joint Mixamo skeleton and skin weights, "
                    "unpose it to a T-pose and export it.",
        epilog=_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", nargs="+", metavar="INPUT",
                   help="mesh file (a rig already in an FBX/GLB is ignored: the mesh is taken as posed); several "
                        "files or folders rig each into OUTDIR/<name>/ and write OUTDIR/summary.csv")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR",
                   help="output folder (written atomically; per input in a batch)")
    p.add_argument("--jobs", type=int, default=1,
                   help="batch: worker processes, each loading the networks once (default: 1)")
    p.add_argument("--overwrite", action="store_true",
                   help="batch: rig inputs whose subfolder a previous run finished (default: skip them)")
    add_common_options(p)
    from autorig.commands.rig_ray import add_ray_options

    add_ray_options(p)
    p.add_argument("--no-preview", action="store_true", help="skip preview.png")
    p.add_argument("--title", default=None, help="title of preview.png (default: the input file name)")
    p.add_argument("--format", default=",".join(DEFAULT_FORMATS),
                   help=f"comma-separated outputs to write, from {','.join(FORMATS)} (default: all but fbx; "
                        "fbx needs pip install -e \".[fbx]\")")
    return p


def parse_formats(s: str) -> list[str]:
    fm = [f.strip().lower() for f in str(s).split(",") if f.strip()]
    bad = [f for f in fm if f not in FORMATS]
    if bad or not fm:
        raise UsageError(f"--format: unknown {', '.join(bad) or '(empty)'}; choose from {','.join(FORMATS)}")
    return list(dict.fromkeys(fm))


class UsageError(Exception):
    exit_code = 2


def run(args) -> int:
    from autorig.errors import AutorigError, InputError
    from autorig.pipeline import MeshInputError

    from autorig.commands.rig_batch import is_batch

    inputs = list(args.input) if isinstance(args.input, (list, tuple)) else [args.input]
    try:
        formats = parse_formats(args.format)
        if "fbx" in formats:
            from autorig.io.fbx_export import require_bpy

            require_bpy()  # one line naming the extra, before any input is read or folder made
        if args.no_preview and "png" in formats:
            formats.remove("png")
        if args.max_vertices is not None and args.max_vertices < 100:
            raise UsageError(f"--max-vertices must be at least 100, got {args.max_vertices}")
        if getattr(args, "jobs", 1) < 1:
            raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
        from autorig.commands.rig_ray import check_ray_options

        check_ray_options(args)
        if getattr(args, "ray", None) is not None:
            if not is_batch(inputs):
                print("autorig: note: one input is rigged in this process; --ray is for batches (several inputs "
                      "or a folder)", file=sys.stderr)
        if is_batch(inputs):
            return _run_batch(args, inputs, formats)
        result, written, report = rig_to_folder(inputs[0], args.output, formats=formats, up_axis=args.up_axis,
                                                device=args.device, max_vertices=args.max_vertices,
                                                weights=args.weights, resolution=args.resolution,
                                                threads=thread_count(args), title=args.title)
    except UsageError as e:
        print(f"autorig rig: error: {e}", file=sys.stderr)
        return 2
    except MeshInputError as e:
        print(f"autorig: error: {_one_line(e)}", file=sys.stderr)
        return e.exit_code
    except (AutorigError, OSError, ValueError) as e:
        print(f"autorig: error: {_one_line(e)}", file=sys.stderr)
        return 1
    for w in result.warnings:
        print(f"autorig: warning: {w}", file=sys.stderr)
    print(summary(result, written, Path(args.output)))
    if "glb" in formats:
        from autorig.commands.view import view_command

        print(f"view it: {view_command(args.output)}")
    return 0


def _run_batch(args, inputs: list[str], formats: list[str]) -> int:
    """Several inputs or a folder: :mod:`autorig.commands.rig_batch`. 1 if any input failed."""
    from autorig.commands.rig_batch import run_batch, worker_threads
    from autorig.commands.view import view_command

    options = {"weights": args.weights, "device": args.device, "max_vertices": args.max_vertices,
               "resolution": args.resolution, "threads": worker_threads(args.jobs, args.threads),
               "formats": formats, "up_axis": args.up_axis, "title": args.title,
               # A worker per core leaves no core for a rig's helper thread (Pipeline.overlap).
               "overlap": args.jobs < (os.cpu_count() or 1)}
    if args.threads is not None:
        thread_count(args)  # the same check as a single rig
    runner = None
    if getattr(args, "ray", None) is not None:
        from autorig.commands.rig_ray import ray_runner, ray_threads

        cpus = args.ray_cpus_per_worker
        # A worker on a single reserved CPU shares it with no helper thread (Pipeline.overlap).
        options.update(threads=ray_threads(cpus, args.threads), overlap=cpus >= 2)
        runner = ray_runner(args.ray, cpus, args.ray_workers, args.ray_transfer)
    t0 = time.perf_counter()
    rows, summary_path = run_batch(inputs, args.output, options, jobs=args.jobs, overwrite=args.overwrite,
                                   runner=runner)
    wall = time.perf_counter() - t0
    count = {s: sum(r.status == s for r in rows) for s in ("ok", "failed", "skipped", "unsupported")}
    print(f"rigged {count['ok']} of {len(rows)} inputs in {wall:.1f}s ({count['failed']} failed, "
          f"{count['skipped']} finished earlier, {count['unsupported']} unsupported); summary: {summary_path}")
    first = next((r for r in rows if r.status in ("ok", "skipped")), None)
    if first is not None and "glb" in formats:
        print(f"view one: {view_command(first.output)}")
    return 1 if count["failed"] else 0


def _one_line(e: BaseException) -> str:
    return " ".join((str(e).strip() or type(e).__name__).split())


def summary(result, written: list[str], outdir: Path) -> str:
    lines = [f"rigged {result.source}: {result.stats.vertices} vertices, {result.stats.faces} faces"
             + (f" (networks on {result.stats.working_vertices})" if result.stats.working_vertices
                != result.stats.vertices else "")]
    lines.append("wrote " + ", ".join(str(outdir / w) for w in written))
    t = result.timings
    stages = [k for k in t if k not in ("total",)]
    lines.append("time: " + ", ".join(f"{k} {t[k]:.2f}s" for k in stages) + f"; total {t.get('total', 0):.2f}s")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------


def rig_to_folder(input_path, outdir, formats=DEFAULT_FORMATS, up_axis=None, device="cpu", max_vertices=8000,
                  weights=None, resolution=None, pipeline=None, title: str | None = None,
                  extra_files: dict | None = None, threads: int | None = None):
    """Run the pipeline and write the chosen outputs atomically into ``outdir``.

    ``extra_files`` maps more file names to ``writer(path)`` callables written in the
    same atomic step. Returns ``(RigResult, written file names, report dict)``.
    Nothing is created at ``outdir`` unless everything succeeds.
    """
    from autorig.pipeline import Pipeline, atomic_output_dir

    outdir = Path(outdir)
    # Refuse an unusable output location before spending time on the networks.
    _check_outdir(outdir)
    if "fbx" in formats:
        from autorig.io.fbx_export import require_bpy

        require_bpy()  # fails at once, with the extra to install, before anything runs
    pipe = pipeline or Pipeline(weights=weights, device=device, max_vertices=max_vertices, resolution=resolution,
                                threads=threads)
    result = pipe.run(input_path, up_axis=up_axis)
    with atomic_output_dir(outdir) as tmp:
        written, export_t = write_outputs(result, tmp, formats, title=title)
        for name, writer in (extra_files or {}).items():
            writer(tmp / name)
            written.append(name)
        report = build_report(result, written, export_t, pipe)
        if "json" in formats:
            (tmp / FILENAMES["json"]).write_text(json.dumps(report, indent=2))
            if FILENAMES["json"] not in written:
                written.append(FILENAMES["json"])
    return result, written, report


def _check_outdir(outdir: Path) -> None:
    from autorig.errors import InputError
    from autorig.pipeline import _OUR_MARKERS

    if outdir.exists():
        if not outdir.is_dir():
            raise InputError(f"{outdir} exists and is not a folder")
        if any(outdir.iterdir()) and not any((outdir / m).exists() for m in _OUR_MARKERS):
            raise InputError(f"{outdir} exists and is not an autorig output folder; choose another -o")


def write_outputs(result, folder: Path, formats=DEFAULT_FORMATS, title: str | None = None) -> tuple[list[str], dict]:
    """Write every requested output except report.json into ``folder``; returns names and seconds per file."""
    written: list[str] = []
    times: dict[str, float] = {}
    writers = {"glb": write_glb, "obj": write_obj, "bvh": write_skeleton_bvh, "npz": write_weights_npz,
               "rig": write_rig_txt, "png": lambda r, p: write_preview(r, p, title=title), "fbx": write_fbx}
    for f in formats:
        if f == "json":
            continue
        t0 = time.perf_counter()
        writers[f](result, folder / FILENAMES[f])
        times[FILENAMES[f]] = time.perf_counter() - t0
        written.append(FILENAMES[f])
    return written, times


def input_pose_animation(result) -> dict:
    """The ``input_pose`` clip: one keyframe of local rotations and the root translation."""
    return {"name": "input_pose", "times": np.array([0.0]), "local_rot": result.local_rot[None],
            "root_pos": result.posed_joints[None, 0]}


def write_glb(result, path: Path) -> None:
    from autorig.io.gltf import write_rigged_glb
    from autorig.io.materials import look_normals

    # The input's primitives, UVs, colours, materials and textures (result.look) are kept.
    write_rigged_glb(path, result.unposed_verts, result.faces, result.weights, result.bind_joints,
                     animations=[input_pose_animation(result)], look=getattr(result, "look", None),
                     normals=look_normals(result))


def write_fbx(result, path: Path) -> None:
    from autorig.io.fbx_export import write_rigged_fbx

    write_rigged_fbx(path, result)


def write_obj(result, path: Path) -> None:
    look = getattr(result, "look", None)
    if look is not None and not look.is_plain:
        from autorig.io.exchange import write_obj_with_look

        # With an .mtl and the textures beside it.
        write_obj_with_look(path, result.unposed_verts, result.faces, look,
                            "autorig unposed T-pose mesh (file units, Y up)")
        return
    write_obj_arrays(path, result.unposed_verts, result.faces, "autorig unposed T-pose mesh (file units, Y up)")


def write_obj_arrays(path: Path, verts, faces, comment: str = "") -> None:
    """Plain OBJ: ``v`` lines and 1-based ``f`` lines (full precision, no materials)."""
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64) + 1
    with open(path, "w") as fh:
        if comment:
            fh.write(f"# {comment}\n")
        np.savetxt(fh, v, fmt="v %.9g %.9g %.9g")
        np.savetxt(fh, f, fmt="f %d %d %d")


def write_skeleton_bvh(result, path: Path) -> None:
    """Offsets from the bind skeleton; one frame, the input pose."""
    from autorig.io.bvh import write_bvh_22

    write_bvh_22(path, result.bind_joints, result.local_rot[None], result.posed_joints[None, 0], fps=30.0)


def write_weights_npz(result, path: Path) -> None:
    from autorig.skeleton import JOINT_NAMES, PARENTS

    with open(path, "wb") as fh:
        np.savez(fh, weights=result.weights.astype(np.float32), joint_names=np.array(JOINT_NAMES),
                 parents=np.asarray(PARENTS, dtype=np.int64), bind_joints=result.bind_joints,
                 posed_joints=result.posed_joints, global_rotations=result.global_rot,
                 local_rotations=result.local_rot, faces=result.faces.astype(np.int64))


def write_rig_txt(result, path: Path) -> None:
    from autorig.io.exchange import write_rignet_rig

    write_rignet_rig(path, result.bind_joints, result.weights)


def write_preview(result, path: Path, title: str | None = None) -> None:
    from autorig.render import render_rig_preview

    render_rig_preview(path, result.input_verts, result.faces, result.posed_joints, result.unposed_verts,
                       result.bind_joints, result.weights, title=title or Path(result.source).name)


def build_report(result, written: list[str], export_times: dict, pipe=None) -> dict:
    import platform
    from dataclasses import asdict

    import autorig
    from autorig.skeleton import JOINT_NAMES

    t = dict(result.timings)
    return {
        "autorig_version": getattr(autorig, "__version__", None) or _version(),
        "input": str(result.source),
        "mesh": asdict(result.stats),
        "output_frame": "file units, Y up (x_out = up_axis_rotation @ x_file)",
        "up_axis_rotation": np.asarray(result.normalization.rotation).tolist(),
        "normalization": result.normalization.to_dict(),
        "bind_height": result.height,
        "weights": result.weights_source,
        "device": getattr(pipe, "device", None),
        "grid_resolution": getattr(pipe, "resolution", None) if pipe is not None and pipe._models else None,
        "timings_s": {k: round(float(v), 4) for k, v in t.items()},
        "export_timings_s": {k: round(float(v), 4) for k, v in export_times.items()},
        "warnings": list(result.warnings),
        "look": _look_summary(result),
        "joints": {n: {"posed": [round(float(x), 6) for x in result.posed_joints[i]],
                       "bind": [round(float(x), 6) for x in result.bind_joints[i]],
                       "confidence": (None if result.confidence is None else round(float(result.confidence[i]), 4))}
                   for i, n in enumerate(JOINT_NAMES)},
        "outputs": list(written) + (["report.json"] if "report.json" not in written else []),
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
    }


def _look_summary(result) -> dict:
    from autorig.io.materials import look_summary

    return look_summary(getattr(result, "look", None))


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("autorig")
    except Exception:  # noqa: BLE001 - metadata absent in a source checkout
        return "unknown"
