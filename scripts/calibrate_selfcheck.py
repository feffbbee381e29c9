"""Measure the self-check against the unposed-mesh error: the tables that chose its knots.

    python scripts/calibrate_selfcheck.py --split val --characters-yaml configs/data/real_characters.yaml \
        --characters ../shared/data/characters -o eval/selfcheck_val
    python scripts/calibrate_selfcheck.py --dataset datasets/cpu_all --split val -o eval/selfcheck_val_anny

For every sample, the pipeline (shipped weights unless ``--weights``) rigs the posed mesh with
the self-check on; the script scores the first rig (before the repair and the second try) and
the rig handed over against the ground truth with the evaluator's unposed-mesh error
(:func:`autorig.evaluate.runner.score`), and writes ``rows.csv`` (per sample: both verdicts,
scores, errors, every check of the first rig, the self-check's seconds) and ``tables.md``:

* the confusion table of the first rig's verdict against ``unposed error > --bad`` (0.1 H):
  the share of bad rigs called check or failed (target >= 90%) and of ``failed`` that are bad
  (target >= 70%);
* the same for the rig handed over, and how many bad first rigs the repair and second try
  brought under ``--bad``, how many good ones they made worse, and their time.

``--rules FILE`` scores with another thresholds file (default: the shipped one), so knots can
be tried on the same rows: ``--rescore rows.csv`` re-judges a previous run's first-rig checks
without rigging again.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _samples(args):
    from autorig.evaluate.runner import iter_samples, samples_from_rigged

    if args.dataset:
        return list(iter_samples(args.dataset, args.split, limit=args.limit,
                                 poses_per_character=args.poses_per_character))
    import yaml

    designs = yaml.safe_load(Path(args.characters_yaml).read_text())["designs"]
    root = Path(args.characters)
    files = [root / f for d in designs.values() if d["split"] == args.split for f in d["files"]]
    files = [f for f in files if f.is_file()]
    return list(samples_from_rigged(files, clips=args.clips, frames_per_clip=args.frames_per_clip,
                                    limit=args.limit))


def confusion(bad: np.ndarray, verdicts: list[str]) -> dict:
    """Counts of (bad, verdict) and the two calibration figures."""
    v = np.asarray(verdicts)
    table = {(b, x): int(((bad == b) & (v == x)).sum()) for b in (True, False) for x in ("good", "check", "failed")}
    n_bad = int(bad.sum())
    flagged = table[(True, "check")] + table[(True, "failed")]
    n_failed = table[(True, "failed")] + table[(False, "failed")]
    return {"table": table, "bad_flagged": flagged / n_bad if n_bad else float("nan"),
            "failed_bad": table[(True, "failed")] / n_failed if n_failed else float("nan"), "n": len(v),
            "n_bad": n_bad}


def table_md(title: str, c: dict, bad: float) -> str:
    t = c["table"]
    lines = [f"**{title}** ({c['n']} rigs, {c['n_bad']} with unposed error > {bad} H)", "",
             "| unposed error | good | check | failed |", "|---|---:|---:|---:|"]
    for b, name in ((True, f"> {bad} H"), (False, f"<= {bad} H")):
        lines.append(f"| {name} | {t[(b, 'good')]} | {t[(b, 'check')]} | {t[(b, 'failed')]} |")
    lines += ["", f"bad rigs called check or failed: {c['bad_flagged']:.1%} (target >= 90%); "
                  f"rigs called failed that are bad: {c['failed_bad']:.1%} (target >= 70%)", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset")
    ap.add_argument("--characters", help="root of the rigged characters (with --characters-yaml)")
    ap.add_argument("--characters-yaml", default=str(REPO / "configs/data/real_characters.yaml"))
    ap.add_argument("--split", default="val")
    ap.add_argument("--clips", type=int, default=3)
    ap.add_argument("--frames-per-clip", type=int, default=2)
    ap.add_argument("--poses-per-character", type=int, default=None)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--weights", default=None)
    ap.add_argument("--rules", default=None, help="thresholds file (default: the shipped one)")
    ap.add_argument("--bad", type=float, default=0.1, help="unposed error (heights) that makes a rig bad")
    ap.add_argument("--rescore", default=None, metavar="ROWS_CSV", help="re-judge a previous run's rows")
    ap.add_argument("-o", "--out", required=True)
    args = ap.parse_args(argv)
    from autorig.selfcheck.verdict import judge, load_rules

    rules = load_rules(args.rules)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.rescore:
        with open(args.rescore, newline="") as fh:
            rows = list(csv.DictReader(fh))
        for r in rows:
            vals = {k[6:]: float(v) for k, v in r.items() if k.startswith("first_") and k[6:] not in (
                "verdict", "score", "error") and v not in ("", None)}
            r["first_verdict"] = judge(vals, rules).verdict
    else:
        rows = rig_rows(args, rules)
        with open(out / "rows.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    bad0 = np.array([float(r["first_error"]) > args.bad for r in rows])
    c0 = confusion(bad0, [r["first_verdict"] for r in rows])
    text = [f"# self-check calibration: {args.dataset or args.characters} split {args.split}", "",
            f"command: `python scripts/{Path(__file__).name} {' '.join(argv or sys.argv[1:])}`", "",
            table_md("first rig (before repair and second try)", c0, args.bad)]
    if not args.rescore:
        bad1 = np.array([float(r["final_error"]) > args.bad for r in rows])
        c1 = confusion(bad1, [r["final_verdict"] for r in rows])
        e0 = np.array([float(r["first_error"]) for r in rows])
        e1 = np.array([float(r["final_error"]) for r in rows])
        changed = np.array([r["chosen"] != "first" or int(r["repaired_vertices"]) > 0 for r in rows])
        s0 = np.array([float(r["first_stretched_faces"]) for r in rows])
        s1 = np.array([float(r["final_stretched_faces"]) for r in rows])
        secs = np.array([float(r["selfcheck_s"]) for r in rows])
        tried = np.array([r["tried"] != "first" for r in rows])
        text += [table_md("rig handed over (after repair and second try)", c1, args.bad),
                 f"rigs the repair or second try changed: {int(changed.sum())} of {len(rows)}; bad first rigs "
                 f"brought to <= {args.bad} H: {int((bad0 & ~bad1).sum())} of {int(bad0.sum())}; good first rigs "
                 f"made bad: {int((~bad0 & bad1).sum())}; unposed error worse by > 0.01 H: "
                 f"{int((e1 > e0 + 0.01).sum())}, better by > 0.01 H: {int((e1 < e0 - 0.01).sum())}", "",
                 f"mean unposed error: first {e0.mean():.4f} H, handed over {e1.mean():.4f} H", "",
                 f"faces stretched > 4x <= 0.5%: first {np.mean(s0 <= 0.005):.1%} of poses, handed over "
                 f"{np.mean(s1 <= 0.005):.1%} (target 95%)", "",
                 f"self-check seconds per rig: median {np.median(secs):.2f}, mean {secs.mean():.2f}; with a second "
                 f"try ({int(tried.sum())} rigs) mean {secs[tried].mean() if tried.any() else 0:.2f}, without "
                 f"{secs[~tried].mean() if (~tried).any() else 0:.2f}", ""]
    (out / "tables.md").write_text("\n".join(text))
    print("\n".join(text))
    return 0


def rig_rows(args, rules) -> list[dict]:
    from autorig.evaluate.runner import Prediction, score
    from autorig.pipeline import Pipeline

    pipe = Pipeline(weights=args.weights, threads=1, selfcheck_rules=rules)
    rows = []
    samples = _samples(args)
    for i, s in enumerate(samples):
        t0 = time.perf_counter()
        res = pipe.run((s.verts, s.faces), up_axis="Y")
        sc = res.selfcheck
        norm = res.normalization

        def out(x):
            return np.asarray(x, dtype=np.float64) / norm.scale + norm.offset

        tol = np.full(22, 0.05)
        first = sc.first
        p0 = Prediction(out(first.skel.posed_joints), weights22=first.unposed.weights,
                        bind_joints=out(first.unposed.bind_joints), unposed_verts=out(first.unposed.verts),
                        global_rot=first.rots.global_rot)
        p1 = Prediction(res.posed_joints, weights22=res.weights, bind_joints=res.bind_joints,
                        unposed_verts=res.unposed_verts, global_rot=res.global_rot)
        m0, _ = score(s, p0, tol)
        m1, _ = score(s, p1, tol)
        row = {"id": s.id, "character": s.character, "kind": s.source_kind,
               "first_verdict": first.verdict.verdict, "first_score": round(first.verdict.score, 4),
               "first_error": round(m0["unposed_error"], 5),
               "final_verdict": sc.verdict.verdict, "final_score": round(sc.verdict.score, 4),
               "final_error": round(m1["unposed_error"], 5), "chosen": sc.chosen,
               "repaired_vertices": sum(a["repaired_vertices"] for a in sc.attempts if a["name"] == sc.chosen),
               "tried": "+".join(a["name"] for a in sc.attempts),
               "selfcheck_s": round(res.timings.get("selfcheck", 0.0), 3),
               "total_s": round(time.perf_counter() - t0, 3),
               "final_stretched_faces": sc.checks.stretched_faces}
        row.update({f"first_{k}": v for k, v in first.checks.values().items()})
        rows.append(row)
        print(f"{i + 1}/{len(samples)} {s.id}: first {row['first_verdict']} {row['first_error']:.3f} -> "
              f"{row['final_verdict']} {row['final_error']:.3f} ({row['chosen']}, {row['selfcheck_s']:.1f}s)",
              flush=True)
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
