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
folder is written atomically. Exit codes: :data:`autorig.errors.EXIT_CODES`.

This module is the command (options, messages, exit codes); the rig of one input into
one folder is :mod:`autorig.commands.rig_folder`, a batch :mod:`autorig.commands.rig_batch`.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from autorig.commands.rig_folder import DEFAULT_FORMATS, FORMATS, rig_to_folder, thread_count
from autorig.errors import UsageError, one_line


def _epilog() -> str:
    from autorig.errors import EXIT_CODES

    return "exit codes:\n" + "\n".join(f"  {k}  {v}" for k, v in EXIT_CODES.items())


def add_common_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--up-axis", default=None, choices=["X", "Y", "Z", "-X", "-Y", "-Z", "x", "y", "z", "-x", "-y", "-z"],
                   help="the input's up axis (default: what the file says, else Y)")
    p.add_argument("--device", default="cpu", help="torch device for the networks (default: cpu)")
    p.add_argument("--max-vertices", type=int, default=8000,
                   help="run the networks on a decimated copy above this many vertices (default: 8000)")
    p.add_argument("--weights", default=None, metavar="PATH",
                   help="folder with jointnet.pt, rotnet.pt, skinnet.pt and optionally facingnet.pt, "
                        "refinenet.pt and frontnet.pt (default: the shipped weights)")
    p.add_argument("--threads", type=int, default=None,
                   help="CPU threads for the networks (default: all cores but one, at least 1: the networks are "
                        "small, and on a busy machine torch's thread pool costs more than it gains)")
    p.add_argument("--resolution", type=int, default=None, help=argparse.SUPPRESS)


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
    p.add_argument("--strict", action="store_true",
                   help=f"exit {STRICT_EXIT} when the self-check's verdict is failed (a batch: exit 1 when any is); "
                        "the rig is still written")
    p.add_argument("--second-try", action=argparse.BooleanOptionalAction, default=True,
                   help="when the self-check does not find the rig good, also try other rigs (one test-time "
                        "view's joints; sides swapped or the body half-turned where the checks point at the "
                        "sides) and keep the best-scoring, handed over as check at best (on by default; "
                        "--no-second-try: the first rig, repaired; docs/selfcheck.md)")
    p.add_argument("--no-preview", action="store_true", help="skip preview.png")
    p.add_argument("--title", default=None, help="title of preview.png (default: the input file name)")
    p.add_argument("--joints", default=None, metavar="JSON",
                   help="joints fixed by hand, kept exactly (the others are decoded around them): "
                        "{\"LeftLeg\": [x, y, z], ...} in the input's coordinates, Mixamo's markers (chin, "
                        "left_wrist, right_wrist, left_elbow, right_elbow, left_knee, right_knee, groin), or an "
                        "earlier output's report.json (one input only)")
    p.add_argument("--format", default=",".join(DEFAULT_FORMATS),
                   help=f"comma-separated outputs to write, from {','.join(FORMATS)} (default: all but fbx; "
                        "fbx needs pip install -e \".[fbx]\")")
    from autorig.io.gltf_compress import COMPRESSIONS

    p.add_argument("--compress", default=None, choices=COMPRESSIONS,
                   help="compress rigged.glb's geometry for the web: draco (KHR_draco_mesh_compression, positions "
                        "quantized to 1/16383 of each part's size) or meshopt (EXT_meshopt_compression, lossless); "
                        "default: uncompressed (docs/formats.md)")
    return p


def parse_formats(s: str) -> list[str]:
    fm = [f.strip().lower() for f in str(s).split(",") if f.strip()]
    bad = [f for f in fm if f not in FORMATS]
    if bad or not fm:
        raise UsageError(f"--format: unknown {', '.join(bad) or '(empty)'}; choose from {','.join(FORMATS)}")
    return list(dict.fromkeys(fm))


def run(args) -> int:
    from autorig.commands.rig_batch import is_batch
    from autorig.errors import AutorigError, MeshInputError
    from autorig.io.joints_file import JointsFileError, read_joints_file

    inputs = list(args.input) if isinstance(args.input, (list, tuple)) else [args.input]
    try:
        formats = parse_formats(args.format)
        if "fbx" in formats:
            from autorig.io.fbx_export import require_bpy

            require_bpy()  # one line naming the extra, before any input is read or folder made
        if args.no_preview and "png" in formats:
            formats.remove("png")
        if getattr(args, "compress", None) and "glb" not in formats:
            raise UsageError(f"--compress {args.compress} compresses rigged.glb: add glb to --format")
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
        given = None
        if getattr(args, "joints", None):
            if is_batch(inputs):
                raise UsageError("--joints fixes the joints of one character: give one input")
            given = read_joints_file(args.joints)  # refused before anything is loaded
        if is_batch(inputs):
            return _run_batch(args, inputs, formats)
        result, written, report = rig_to_folder(inputs[0], args.output, formats=formats, up_axis=args.up_axis,
                                                device=args.device, max_vertices=args.max_vertices,
                                                weights=args.weights, resolution=args.resolution,
                                                threads=thread_count(args), title=args.title, given_joints=given,
                                                second_try=bool(getattr(args, "second_try", True)),
                                                compress=getattr(args, "compress", None))
    except UsageError as e:
        print(f"autorig rig: error: {e}", file=sys.stderr)
        return 2
    except JointsFileError as e:
        print(f"autorig: error: {one_line(e)}", file=sys.stderr)
        return e.exit_code
    except MeshInputError as e:
        print(f"autorig: error: {one_line(e)}", file=sys.stderr)
        return e.exit_code
    except (AutorigError, OSError, ValueError) as e:
        print(f"autorig: error: {one_line(e)}", file=sys.stderr)
        return 1
    for w in result.warnings:
        print(f"autorig: warning: {w}", file=sys.stderr)
    print(summary(result, written, Path(args.output)))
    if "glb" in formats:
        from autorig.commands.view import view_command

        print(f"view it: {view_command(args.output)}")
    print(verdict_line(result))
    return STRICT_EXIT if getattr(args, "strict", False) and result.verdict == "failed" else 0


#: what ``autorig rig --strict`` returns when the self-check's verdict is ``failed`` (EXIT_CODES)
STRICT_EXIT = 10


def verdict_line(result) -> str:
    """The last line ``autorig rig`` prints: the self-check's verdict, score and reasons."""
    sc = getattr(result, "selfcheck", None)
    if sc is None:
        return "verdict: not checked"
    v = sc.verdict
    tail = f": {', '.join(v.reasons)}" if v.reasons else ""
    tried = f"; kept the second try's {sc.chosen!r}" if sc.chosen != "first" else ""
    return f"verdict: {v.verdict} (score {v.score:.2f}){tail}{tried}"


def _run_batch(args, inputs: list[str], formats: list[str]) -> int:
    """Several inputs or a folder: :mod:`autorig.commands.rig_batch`. 1 if any input failed."""
    from autorig.commands.rig_batch import run_batch, worker_threads
    from autorig.commands.view import view_command

    options = {"weights": args.weights, "device": args.device, "max_vertices": args.max_vertices,
               "resolution": args.resolution, "threads": worker_threads(args.jobs, args.threads),
               "formats": formats, "up_axis": args.up_axis, "title": args.title,
               "second_try": bool(getattr(args, "second_try", True)),
               "compress": getattr(args, "compress", None),
               # A worker per core leaves no core for a rig's helper thread (Pipeline.overlap).
               "overlap": args.jobs < (os.cpu_count() or 1)}
    if args.threads is not None:
        thread_count(args)  # the same check as a single rig
    runner = None
    if getattr(args, "ray", None) is not None:
        from autorig.commands.rig_ray import ray_runner, ray_threads

        cpus = args.ray_cpus_per_worker
        # A worker on a single reserved CPU shares it with no helper thread (Pipeline.overlap).
        options.update(threads=ray_threads(cpus, args.threads), overlap=cpus >= 2,
                       # absolute: a Ray worker's working folder is not this one
                       weights=os.path.abspath(args.weights) if args.weights else None)
        runner = ray_runner(args.ray, cpus, args.ray_workers, args.ray_transfer)
    t0 = time.perf_counter()
    rows, summary_path = run_batch(inputs, args.output, options, jobs=args.jobs, overwrite=args.overwrite,
                                   runner=runner)
    wall = time.perf_counter() - t0
    count = {s: sum(r.status == s for r in rows) for s in ("ok", "failed", "skipped", "unsupported")}
    verdicts = {v: sum(r.verdict == v for r in rows) for v in ("good", "check", "failed")}
    print(f"rigged {count['ok']} of {len(rows)} inputs in {wall:.1f}s ({count['failed']} failed, "
          f"{count['skipped']} finished earlier, {count['unsupported']} unsupported); summary: {summary_path}")
    first = next((r for r in rows if r.status in ("ok", "skipped")), None)
    if first is not None and "glb" in formats:
        print(f"view one: {view_command(first.output)}")
    print(f"verdicts: {verdicts['good']} good, {verdicts['check']} check, {verdicts['failed']} failed")
    return 1 if count["failed"] or (getattr(args, "strict", False) and verdicts["failed"]) else 0


def summary(result, written: list[str], outdir: Path) -> str:
    lines = [f"rigged {result.source}: {result.stats.vertices} vertices, {result.stats.faces} faces"
             + (f" (networks on {result.stats.working_vertices})" if result.stats.working_vertices
                != result.stats.vertices else "")]
    lines.append("wrote " + ", ".join(str(outdir / w) for w in written))
    t = result.timings
    stages = [k for k in t if k not in ("total",)]
    lines.append("time: " + ", ".join(f"{k} {t[k]:.2f}s" for k in stages) + f"; total {t.get('total', 0):.2f}s")
    return "\n".join(lines)
