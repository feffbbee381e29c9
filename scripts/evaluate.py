#!/usr/bin/env python
"""Score rigging methods on a test set with the paper's metrics (Table 1) and more.

    python scripts/evaluate.py --dataset DIR --methods ours,template_fit,gt_joints \
        [--external NAME=DIR ...] [--weights PATH] [--limit N] -o OUTDIR

DIR is a builder dataset folder (its ``test/`` shards; ``--split`` picks another) or a
folder of shards. Methods: ``ours``, ``ours_ik``, ``template_fit``, ``gt_joints`` (see
``autorig/evaluate/runner.py``); ``--external NAME=DIR`` adds predictions made by other
programs (RigNet ``{id}_rig.txt`` or Pinocchio ``{id}/skeleton.out`` +
``attachment.out``), in the frame of the meshes ``--export-meshes`` writes.

Writes OUTDIR/per_sample.csv, per_character.csv, per_joint.csv, table.md, summary.json,
per_joint_error.png and worst_cases.png. table.md and summary.json ("groups") also give rows
per character source (anny bodies, real characters) and for T-pose inputs (``rest:`` clips
and frame 0 of mocap clips); joints a rule placed (shard ``joint_placed``) are left out.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autorig.errors import AutorigError, InputError  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--dataset", help="dataset folder (builder output or a folder of shards)")
    src.add_argument("--characters", nargs="+", metavar="PATH",
                     help="rigged FBX/GLB files or folders of them, posed with frames of their own clips")
    ap.add_argument("--clips", type=int, default=3, help="with --characters: clips per character")
    ap.add_argument("--frames-per-clip", type=int, default=2, help="with --characters: frames per clip")
    ap.add_argument("--split", default="test")
    ap.add_argument("--methods", default="template_fit,gt_joints", help="comma-separated method names")
    ap.add_argument("--external", action="append", default=[], metavar="NAME=DIR",
                    help="score predictions another program wrote (repeatable)")
    ap.add_argument("--weights", default=None, help="weights folder for ours / ours_ik (default: shipped)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--limit", type=int, default=None, help="at most N samples")
    ap.add_argument("--poses-per-character", type=int, default=None)
    ap.add_argument("--repose-frames", type=int, default=4, help="GT poses used for the re-pose error")
    ap.add_argument("--export-meshes", default=None, metavar="DIR",
                    help="also write each test mesh as DIR/{id}.obj (input for external programs)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("-o", "--out", required=True, help="output folder")
    ap.add_argument("-q", "--quiet", action="store_true")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        from autorig.evaluate import runner

        names = [m.strip() for m in args.methods.split(",") if m.strip()]
        methods = [runner.make_method(n, args.weights, args.device) for n in names]
        for spec in args.external:
            if "=" not in spec:
                raise InputError(f"--external expects NAME=DIR, got {spec!r}")
            name, folder = spec.split("=", 1)
            methods.append(runner.ExternalMethod(name.strip(), folder.strip()))
        if not methods:
            raise InputError("no methods to evaluate")
        if args.dataset:
            samples = list(runner.iter_samples(args.dataset, args.split, args.limit, args.repose_frames,
                                               args.poses_per_character))
            source = f"Dataset `{args.dataset}` (split `{args.split}`)"
        else:
            files = []
            for p in map(Path, args.characters):
                if p.is_dir():
                    files += sorted(f for f in p.rglob("*") if f.suffix.lower() in (".fbx", ".glb", ".gltf"))
                elif p.is_file():
                    files.append(p)
                else:
                    raise InputError(f"{p}: no such file or folder")
            samples = list(runner.samples_from_rigged(files, args.clips, args.frames_per_clip, args.repose_frames,
                                                      args.limit))
            source = f"{len(files)} rigged characters posed with their own clips"
        if not samples:
            raise InputError("no test samples")
        if args.export_meshes:
            runner.export_meshes(samples, args.export_meshes)
        t0 = time.perf_counter()
        say = None if args.quiet else (lambda m: print(m, flush=True))
        records = runner.evaluate(samples, methods, progress=say)
        wall = time.perf_counter() - t0
        header = (f"{source}, {len(samples)} samples from "
                  f"{len({s.character for s in samples})} characters; methods {', '.join(m.name for m in methods)}; "
                  f"{wall:.0f} s wall-clock.\n\nCommand: `python scripts/evaluate.py "
                  + " ".join(sys.argv[1:] if argv is None else argv) + "`")
        summary = runner.write_outputs(records, args.out, header=header, plots=not args.no_plots)
    except AutorigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        print((Path(args.out) / "table.md").read_text())
        failed = {k: int(v["failed"]) for k, v in summary.items() if v["failed"]}
        if failed:
            print(f"failed samples per method: {failed} (see summary.json)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
