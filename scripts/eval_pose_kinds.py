#!/usr/bin/env python
"""Score the shipped weights on random-sampler poses and on mocap poses separately, per split.

    python scripts/eval_pose_kinds.py --config configs/data/cpu.yaml --splits val,test \
        --characters 6 --poses 4 -o OUTDIR [key=value ...]

Takes the first ``--characters`` anny characters of each split of the data config's own
character split (held out from training for val/test), builds each twice with
``--poses`` poses: once with ``poses.mocap_fraction=0`` (the anatomical random sampler
only) and once with ``poses.mocap_fraction=1`` (the config's BVH roots only; the clip
split keeps val/test clips out of training). Each pose is grouped by the clip id the
builder recorded, so a split without mocap frames shows up as missing rows, not as
random poses under the mocap heading. Runs method ``ours`` of
``autorig/evaluate/runner.py`` and writes OUTDIR/{random,mocap}/{split}/ (the runner's
CSVs and table) and OUTDIR/summary.md.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autorig.errors import AutorigError, InputError  # noqa: E402

KINDS = {"random": ["poses.mocap_fraction=0", "poses.bvh_roots=[]"], "mocap": ["poses.mocap_fraction=1"]}


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="data config (configs/data/<name>.yaml)")
    ap.add_argument("--splits", default="val,test")
    ap.add_argument("--characters", type=int, default=6, help="characters per split")
    ap.add_argument("--poses", type=int, default=4, help="poses per character and pose kind")
    ap.add_argument("--kinds", default="random,mocap")
    ap.add_argument("--weights", default=None, help="weights folder (default: shipped)")
    ap.add_argument("-o", "--out", required=True)
    ap.add_argument("overrides", nargs="*", help="key=value data-config overrides")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        import numpy as np

        from autorig.data.build import _init_worker, build_character, load_config, plan_characters, write_npz
        from autorig.evaluate import runner

        splits = [s.strip() for s in args.splits.split(",") if s.strip()]
        kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
        bad = [k for k in kinds if k not in KINDS]
        if bad:
            raise InputError(f"unknown pose kind {bad[0]!r}; choose from {', '.join(KINDS)}")
        out = Path(args.out)
        method = runner.make_method("ours", args.weights)
        rows = []
        for kind in kinds:
            cfg = load_config(args.config, list(args.overrides) + [f"poses.per_character={args.poses}"] + KINDS[kind])
            _init_worker(cfg)
            tasks = plan_characters(cfg)
            for split in splits:
                picked = [t for t in tasks if t.split == split and t.kind == "anny"][: args.characters]
                if not picked:
                    raise InputError(f"no anny characters in split {split!r}")
                folder = out / kind / split / "shards"
                folder.mkdir(parents=True, exist_ok=True)
                for t in picked:
                    path = folder / f"{t.id}.npz"
                    if not path.exists():
                        arrays, _ = build_character(t, cfg)
                        write_npz(path, arrays)
                samples = list(runner.iter_samples(folder, split))
                t0 = time.perf_counter()
                records = runner.evaluate(samples, [method], progress=lambda m: print(f"{kind} {split} {m}", flush=True))
                wall = time.perf_counter() - t0
                runner.write_outputs(records, out / kind / split, plots=False,
                                     header=f"{kind} poses, split {split}, {len(picked)} characters; {wall:.0f} s")
                # Group by what the builder recorded, not by what was asked for.
                for got in ("random", "mocap"):
                    rs = [r for r in records if not r.error
                          and (r.sample.clip.startswith("random:") == (got == "random"))]
                    if not rs:
                        continue
                    pj = np.concatenate([r.per_joint for r in rs])
                    pj = pj[np.isfinite(pj)]
                    rows.append((split, got, len({r.sample.character for r in rs}), len(rs),
                                 float(np.mean([r.metrics["mpjpe"] for r in rs])),
                                 float(np.median([r.metrics["mpjpe"] for r in rs])),
                                 float((pj > 0.1).mean()),
                                 float(np.mean([r.metrics["skin_precision"] for r in rs])),
                                 float(np.mean([r.metrics["skin_recall"] for r in rs]))))
                if not any(r.sample.clip.startswith("random:") == (kind == "random") for r in records):
                    print(f"{kind} {split}: the builder drew no {kind} poses (see the config's poses.bvh_roots)",
                          file=sys.stderr, flush=True)
                failed = sum(1 for r in records if r.error)
                if failed:
                    print(f"{kind} {split}: {failed} samples failed (see summary.json)", flush=True)
        lines = ["| split | poses | characters | samples | MPJPE mean | MPJPE median | joints > 0.1 h "
                 "| skin P / R |", "|---|---|---:|---:|---:|---:|---:|---|"]
        for split, got, nc, ns, mean, med, frac, sp, sr in rows:
            lines.append(f"| {split} | {got} | {nc} | {ns} | {mean:.3f} | {med:.3f} | {100 * frac:.1f}% "
                         f"| {100 * sp:.1f}% / {100 * sr:.1f}% |")
        text = "\n".join(lines) + "\n"
        (out / "summary.md").write_text(text)
        print(text)
    except (AutorigError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
