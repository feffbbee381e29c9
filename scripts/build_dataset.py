#!/usr/bin/env python
"""Build an autorig training dataset (docs/DESIGN.md shard format).

    python scripts/build_dataset.py --config configs/data/tiny.yaml --out DIR [key=value ...]

Overrides use dotted keys into the YAML, e.g. ``workers=1 poses.per_character=5
sdf.resolution=48 characters.sources.0.count=10``. Re-running on the same DIR
resumes: finished shards are skipped. ``--splits val,test`` builds only those splits (the
same shards a full build writes), enough to evaluate weights. Errors print one line and exit 1.

``--ray [ADDRESS]`` builds the characters on a Ray cluster (the ``ray`` extra; docs/distributed.md):
the same shards, byte for byte, and the same manifest hash as a local build. DIR and the
config's character and BVH roots must be on storage every node sees at the same path.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="configs/data/<name>.yaml")
    ap.add_argument("--out", required=True, help="output dataset folder")
    ap.add_argument("--workers", type=int, default=None, help="processes (default: the config's)")
    ap.add_argument("--limit", type=int, default=None, help="build only the first N planned characters")
    ap.add_argument("--splits", default=None, metavar="S[,S]",
                    help="build only these splits' characters, e.g. val,test (same shards as a full build)")
    ap.add_argument("--no-progress", action="store_true")
    from autorig.ray_pool import add_ray_options, ray_option_error

    add_ray_options(ap, task="build", address_help="Write --ray=ADDRESS before overrides")
    ap.add_argument("overrides", nargs="*", help="key=value config overrides")
    args = ap.parse_args(argv)
    err = ray_option_error(args, local_option="--workers" if args.workers is not None else None,
                           swallowed=lambda address: "=" in address)   # a key=value override taken as the address
    if err:
        ap.error(err)
    try:
        from autorig.data.build import build_dataset, load_config

        if not Path(args.config).is_file():
            raise FileNotFoundError(f"config not found: {args.config}")
        cfg = load_config(args.config, args.overrides)
        executor = None
        if args.ray is not None:
            from autorig.data.build_ray import ray_executor
            from autorig.ray_pool import require_ray

            require_ray()  # before anything is planned or written
            executor = ray_executor(args.ray, args.ray_cpus_per_worker, args.ray_workers)
        manifest = build_dataset(cfg, args.out, workers=args.workers, progress=not args.no_progress, executor=executor,
                                 limit=args.limit,
                                 splits=None if args.splits is None else [x for x in args.splits.split(",") if x])
    except KeyboardInterrupt:
        print("interrupted; re-run the same command to resume", file=sys.stderr)
        return 130
    except Exception as e:  # one line for the user, never a traceback
        print(f"build_dataset: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    t = manifest["total"]
    print(json.dumps({"out": str(args.out), "characters": t["characters"], "samples": t["samples"],
                      "failed": len(manifest["failed"]), "content_hash": manifest["content_hash"],
                      "stylised_fraction": manifest["stylised_fraction"],
                      "wall_seconds": round(manifest["timings"]["wall_seconds_last_run"], 1)}))
    if manifest["failed"]:
        print(f"build_dataset: {len(manifest['failed'])} character(s) failed, listed in manifest.json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
