#!/usr/bin/env python
"""Copy trained checkpoints into a weights folder, keeping only what inference needs.

    python scripts/export_weights.py --jointnet runs/jointnet/best.pt --rotnet runs/rotnet/best.pt \
        --skinnet runs/skinnet/best.pt [--facingnet runs/facingnet/best.pt] [--refinenet runs/refinenet/best.pt] \
        [--frontnet runs/frontnet/best.pt] --out autorig/weights

The optimiser, scheduler and RNG states are dropped (they triple the size and only serve
--resume); the model weights, config, git revision, data manifest hash, step and
validation metrics are kept, so a shipped file still says how it was made.
``--rotnet-views N`` sets RotNet's test-time views (``config.predict``: N equal turns
about the vertical, each mirrored; autorig/models/rotnet.py ``rotations_over_views``) for
a RotNet trained before its config had them; 1 with ``--no-rotnet-mirror`` is one view.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

KEEP = ("format", "net", "model", "step", "epoch", "config", "git_revision", "data_manifest_hash",
        "best_metric", "metrics", "tuned_from", "tuned_data_manifest_hash")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for net in ("jointnet", "rotnet", "skinnet"):
        ap.add_argument(f"--{net}", required=True, help=f"{net} checkpoint (best.pt or last.pt)")
    ap.add_argument("--facingnet", help="optional FacingNet checkpoint (the joint decoder's facing)")
    ap.add_argument("--refinenet", help="optional RefineNet checkpoint (an offset for every decoded joint)")
    ap.add_argument("--frontnet", help="optional FrontNet checkpoint (front or back of a labelled-sides reading)")
    ap.add_argument("--rotnet-views", type=int, default=None,
                    help="write RotNet's config.predict: this many turns about the vertical, each mirrored")
    ap.add_argument("--no-rotnet-mirror", action="store_true", help="with --rotnet-views: no mirrored views")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    if args.rotnet_views is not None and args.rotnet_views < 1:
        print(f"export_weights: error: --rotnet-views must be at least 1, got {args.rotnet_views}", file=sys.stderr)
        return 1
    from autorig.errors import AutorigError
    from autorig.train.checkpoint import load_checkpoint, save_checkpoint

    try:
        for net in ("jointnet", "rotnet", "skinnet", "facingnet", "refinenet", "frontnet"):
            if getattr(args, net) is None:
                continue
            state = load_checkpoint(getattr(args, net))
            if state.get("net") != net:
                raise AutorigError(f"{getattr(args, net)} is a {state.get('net')!r} checkpoint, not {net}")
            slim = {k: state[k] for k in KEEP if k in state}
            if net == "rotnet" and args.rotnet_views is not None:
                slim["config"] = {**slim["config"], "predict": {"yaw_views": int(args.rotnet_views),
                                                                "mirror": not args.no_rotnet_mirror}}
            path = save_checkpoint(Path(args.out) / f"{net}.pt", slim)
            print(f"{path}: {path.stat().st_size / 1e6:.2f} MB, step {slim.get('step')}, metrics {slim.get('metrics')}")
    except AutorigError as e:
        print(f"export_weights: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
