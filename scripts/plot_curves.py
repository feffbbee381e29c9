#!/usr/bin/env python
"""Learning curves of a run from its metrics.csv: the training loss and validation metrics against the
training step or the CPU-hours spent (each trainer logs its process's CPU time per segment, ``cpu_s``).

    python scripts/plot_curves.py runs/release/sides/jointnet/metrics.csv -o docs/curves_jointnet_sides.png \
        --x cpu_hours --metrics val/anny/mpjpe val/real/mpjpe
    python scripts/plot_curves.py runs/release/{sides,jitter,extra}/jointnet/metrics.csv --labels sides jitter extra \
        -o docs/curves_jointnet_chain.png --metrics val/anny/mpjpe val/real/mpjpe

Several metrics.csv files are a chain of runs, each fine-tuned from the one before: each starts where the
one before ended, in its own colour.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("metrics_csv", nargs="+", help="one run's metrics.csv, or a chain of runs in order")
    ap.add_argument("--labels", nargs="+", default=None, help="the runs' names (as many as the files)")
    ap.add_argument("-o", "--out", required=True, help="PNG to write")
    ap.add_argument("--metrics", nargs="+", default=["val_mpjpe"], help="validation columns to plot")
    ap.add_argument("--x", choices=("step", "cpu_hours"), default="cpu_hours")
    ap.add_argument("--title", default="")
    args = ap.parse_args(argv)

    from autorig.train.plots import plot_curves

    try:
        out = plot_curves(args.metrics_csv, args.out, args.metrics, title=args.title, x=args.x, labels=args.labels)
    except (OSError, KeyError, ValueError) as e:
        print(f"plot_curves: error: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
