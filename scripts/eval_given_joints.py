#!/usr/bin/env python
"""What a minute of fixing buys: the unposed-mesh error of the worst rigs, and with 2 or 5 true joints given.

    python scripts/eval_given_joints.py [--characters ../shared/data/characters] [--split val]
                                        [--clips 2] [--frames 2] [--worst 0.1] [--given 2,5] [--weights DIR]

The real characters of ``configs/data/real_characters.yaml``'s ``--split`` are posed with their own
clips as the evaluator poses them (:func:`autorig.evaluate.runner.samples_from_rigged`: ``--clips``
clips x ``--frames`` frames each, a random yaw). Every pose is rigged automatically and scored
(:func:`autorig.evaluate.runner.score`); the worst ``--worst`` share by unposed-mesh error is then
rigged again with the ``k`` joints of each ``--given`` count given at their true positions: the
``k`` joints the automatic rig placed worst, the ones a person would move first. Printed: the mean
unposed-mesh error and MPJPE of those poses (lengths in heights), automatic and with each ``k``,
and the same means over every pose.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def split_files(characters: Path, split: str) -> list[Path]:
    """The character files of one split of configs/data/real_characters.yaml that exist here."""
    import yaml

    cfg = yaml.safe_load((ROOT / "configs" / "data" / "real_characters.yaml").read_text())
    out = []
    for d in (cfg.get("designs") or {}).values():
        if d.get("split") == split:
            out += [characters / f for f in d.get("files", []) if (characters / f).is_file()]
    return sorted(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--characters", default=str(ROOT.parent / "shared" / "data" / "characters"))
    ap.add_argument("--split", default="val")
    ap.add_argument("--clips", type=int, default=2)
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--worst", type=float, default=0.1, help="share of poses, by unposed error (default: 0.1)")
    ap.add_argument("--given", default="2,5", help="joint counts to give (default: 2,5)")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--limit", type=int, default=None, help="at most this many poses")
    args = ap.parse_args()

    import torch

    from autorig.evaluate.runner import Prediction, samples_from_rigged, score
    from autorig.io.joints_file import GivenJoints
    from autorig.pipeline import Pipeline
    from autorig.skeleton import JOINT_NAMES

    torch.set_num_threads(1)
    files = split_files(Path(args.characters), args.split)
    if not files:
        print(f"no {args.split} characters under {args.characters}", file=sys.stderr)
        return 1
    pipe = Pipeline(weights=args.weights, threads=1)
    ks = [int(k) for k in args.given.split(",") if k.strip()]

    def rig(sample, given=None):
        res = pipe.run((sample.verts, sample.faces), up_axis="Y", given_joints=given)
        pred = Prediction(np.asarray(res.posed_joints), weights22=np.asarray(res.weights),
                          bind_joints=np.asarray(res.bind_joints), unposed_verts=np.asarray(res.unposed_verts),
                          global_rot=np.asarray(res.global_rot))
        return score(sample, pred, tol(sample))

    def tol(sample):
        # the joint IoU's tolerance: not reported here, so not measured (the shape diameter is slow)
        return np.full(len(JOINT_NAMES), 0.05 * sample.height)

    t0 = time.perf_counter()
    rows = []
    for s in samples_from_rigged(files, clips=args.clips, frames_per_clip=args.frames, limit=args.limit):
        try:
            m, per_joint = rig(s)
        except Exception as e:  # noqa: BLE001 - a pose the pipeline refuses is reported, not fatal
            print(f"{s.id}: skipped ({type(e).__name__}: {e})", file=sys.stderr)
            continue
        rows.append((s, m, per_joint))
        print(f"{s.id}: unposed {m['unposed_error']:.4f}, mpjpe {m['mpjpe']:.4f}", flush=True)
    rows.sort(key=lambda r: -r[1]["unposed_error"])
    n_worst = max(1, int(round(args.worst * len(rows))))
    worst = rows[:n_worst]
    res = {0: [(m["unposed_error"], m["mpjpe"]) for _, m, _ in worst]}
    picked = {}
    for k in ks:
        res[k] = []
        for s, m, pj in worst:
            err = np.where(np.isfinite(pj) & s.valid, pj, -1.0)
            idx = [int(j) for j in np.argsort(-err)[:k] if err[j] >= 0]
            picked.setdefault(s.id, {})[k] = [JOINT_NAMES[j] for j in idx]
            g = GivenJoints({JOINT_NAMES[j]: s.joints[j].copy() for j in idx}, "truth")
            mk, _ = rig(s, g)
            res[k].append((mk["unposed_error"], mk["mpjpe"]))
    wall = time.perf_counter() - t0

    print()
    print(f"{len(files)} {args.split} characters, {len(rows)} poses ({args.clips} clips x {args.frames} frames), "
          f"worst {n_worst} by unposed error; {wall:.0f} s")
    print("| joints given (the worst-placed, at their true positions) | unposed error, worst poses | "
          "MPJPE, worst poses |")
    print("|---|---:|---:|")
    for k in [0] + ks:
        u = np.mean([a for a, _ in res[k]])
        j = np.mean([b for _, b in res[k]])
        print(f"| {k if k else 'none (automatic)'} | {u:.4f} | {j:.4f} |")
    print(f"all {len(rows)} poses, automatic: unposed {np.mean([m['unposed_error'] for _, m, _ in rows]):.4f}, "
          f"MPJPE {np.mean([m['mpjpe'] for _, m, _ in rows]):.4f}")
    for sid, d in picked.items():
        print(f"  {sid}: " + "; ".join(f"{k}: {', '.join(v)}" for k, v in d.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
