#!/usr/bin/env python
"""Cost of reading JointNet's heatmaps: argmax vs the skeleton decoder, plain vs 8-view TTA.

    python scripts/benchmark_decode.py [--checkpoint autorig/weights/jointnet.pt] [--data DIR] [--reps 10]

(With a checkpoint that centres its joints, ``decode.centre_voxels``, the skeleton decoder is also
timed without it.)

Inputs are real SDF grids when --data names a dataset (its validation split), else one
synthetic blob grid at the checkpoint's resolution. Prints medians per mesh (batch 1, CPU,
eval mode, 1 torch thread unless --threads) and each figure's ratio to one plain forward pass
measured in the same run.
"""
from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def median_s(fn, reps: int) -> float:
    fn()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default=str(Path(__file__).resolve().parents[1] / "autorig/weights/jointnet.pt"))
    ap.add_argument("--data", default=None)
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)

    import torch

    from autorig.models import load_model
    from autorig.models.joint_decode import decode_joints
    from autorig.models.jointnet import canonical_logits, sdf_to_input, tta_logits
    from autorig.train.checkpoint import load_checkpoint

    torch.set_num_threads(args.threads)
    state = load_checkpoint(args.checkpoint)
    net = load_model(state)
    R = int(net.hparams["resolution"])
    if args.data:
        from autorig.train.datasets import JointNetDataset, list_shards

        b = JointNetDataset(list_shards(args.data, "val")[:1], resolution=R)[0]
        sdf, origin, vs = b["sdf"], b["origin"].astype(np.float64), float(b["voxel_size"])
    else:  # a capsule-ish blob: enough structure for peaks
        g = (np.arange(R) + 0.5) / R - 0.5
        X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
        sdf = (np.sqrt((X / 0.15) ** 2 + (Y / 0.45) ** 2 + (Z / 0.1) ** 2) - 1.0).astype(np.float32) * 0.1
        origin, vs = np.full(3, -0.5), 1.0 / R
    sdf_t = torch.from_numpy(np.asarray(sdf, np.float32))[None]
    x = sdf_to_input(sdf_t, torch.tensor([vs]), float(net.hparams.get("clip_voxels", 8.0)))[:, None]
    skel = {**dict(getattr(net, "decode", {})), "method": "skeleton"}
    if "prior" not in skel:
        print("note: checkpoint has no bone-length prior; the skeleton decoder runs with a flat prior")
    with torch.inference_mode():
        logits = net(x)[-1]
    rows = []
    with torch.inference_mode():
        rows.append(("forward (1 view)", median_s(lambda: net(x)[-1], args.reps)))
        rows.append(("forward, 8-view TTA", median_s(lambda: tta_logits(net, x), max(2, args.reps // 4))))
        # labelled sides (decode.canonical): the grid turned to face +Z, plus its mirrored view
        rows.append(("forward, canonical x2", median_s(lambda: canonical_logits(net, x, np.array([1])), args.reps)))
    dec = lambda cfg: decode_joints(logits, sdf_t, origin[None], np.array([vs]), R, cfg)  # noqa: E731
    rows.append(("decode argmax", median_s(lambda: dec({"method": "argmax"}), args.reps)))
    rows.append(("decode skeleton", median_s(lambda: dec(skel), args.reps)))
    if float(skel.get("centre_voxels", 0.0)) > 0:   # what centring the limb joints adds
        rows.append(("  without centring", median_s(lambda: dec({**skel, "centre_voxels": 0.0}), args.reps)))
    print(f"machine: {platform.processor() or platform.machine()}, {torch.get_num_threads()} torch thread(s), "
          f"torch {torch.__version__}; JointNet {sum(p.numel() for p in net.parameters()):,} params at {R}^3")
    base = rows[0][1]
    for name, t in rows:
        print(f"{name:22s} {1000 * t:9.1f} ms   x{t / base:6.2f} of one forward pass")
    return 0


if __name__ == "__main__":
    sys.exit(main())
