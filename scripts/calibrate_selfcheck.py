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
    ap.add_argument("--candidates", default=None,
                    help="second-try candidates, comma-separated (default: the pipeline's)")
    ap.add_argument("--bad", type=float, default=0.1, help="unposed error (heights) that makes a rig bad")
    ap.add_argument("--rescore", default=None, metavar="DIR",
                    help="re-judge a previous run's rows.csv and attempts.jsonl (in DIR) without rigging again")
    ap.add_argument("--fit", default=None, metavar="THRESHOLDS_JSON",
                    help="choose the knots on these rows (see fit_rules) and write them to this file")
    ap.add_argument("--recall", type=float, default=0.9, help="--fit: share of bad rigs to call check or failed")
    ap.add_argument("--precision", type=float, default=0.8,
                    help="--fit: share of bad rigs among those past a check's fail knot")
    ap.add_argument("--check-precision", type=float, default=0.4,
                    help="--fit: share of bad rigs among those past a check's check knot, before recall moves it")
    ap.add_argument("--picture", default=None, metavar="SAMPLE_ID",
                    help="rig this sample again and draw its input, first unposed mesh and the one handed over "
                         "(OUT/SAMPLE_ID.png); nothing else is done")
    ap.add_argument("-o", "--out", required=True)
    args = ap.parse_args(argv)
    if args.picture:
        return picture(args)
    from autorig.selfcheck.verdict import judge, load_rules

    rules = load_rules(args.rules)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from autorig.selfcheck.stage import CANDIDATES

    cands = [c for c in args.candidates.split(",") if c] if args.candidates is not None else list(CANDIDATES)
    if args.rescore:
        src = Path(args.rescore)
        with open(src / "rows.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
    else:
        rows = rig_rows(args, rules)
        src = out
    with open(src / "attempts.jsonl") as fh:
        attempts = {d["id"]: d["attempts"] for d in map(json.loads, fh)}
    if args.fit:
        from autorig.selfcheck.verdict import rules_to_json

        # on the rig handed over without a second try (the first rig after its weight repair): the
        # verdict is the handed-over rig's
        rules = fit_rules([(a[1]["checks"], a[1]["error"]) for a in (attempts[r["id"]] for r in rows)], rules,
                          args.bad, args.recall, args.precision, args.check_precision)
        meta = {"chosen_by": f"python scripts/{Path(__file__).name} {' '.join(argv or sys.argv[1:])}",
                "rows": len(rows), "bad": args.bad, "recall": args.recall, "precision": args.precision}
        Path(args.fit).write_text(rules_to_json(rules, meta))
    for r in rows:   # the first rig's verdict under these rules
        r["first_verdict"] = judge(_first_values(r), rules).verdict
    bad0 = np.array([float(r["first_error"]) > args.bad for r in rows])
    c0 = confusion(bad0, [r["first_verdict"] for r in rows])
    text = [f"# self-check calibration: {args.dataset or args.characters or args.rescore} split {args.split}", "",
            f"command: `python scripts/{Path(__file__).name} {' '.join(argv or sys.argv[1:])}`", "",
            table_md("first rig (before repair and second try)", c0, args.bad)]
    runs = [("repair only (`--no-second-try`)", [])]
    if cands:
        runs.append((f"repair and second try (the default; {','.join(cands)})", cands))
    for label, cs in runs:
        for r in rows:   # the rig handed over under these rules
            sim = simulate(attempts[r["id"]][1:], rules, cs)
            r.update(final_verdict=sim["verdict"].verdict, final_score=round(sim["verdict"].score, 4),
                     final_error=sim["attempt"]["error"], chosen=sim["attempt"]["name"],
                     repaired_vertices=sim["attempt"]["repaired_vertices"], tried="+".join(sim["tried"]),
                     selfcheck_s=round(sim["seconds"], 3),
                     final_stretched_faces=sim["attempt"]["checks"]["stretched_faces"])
        text += handed_over(rows, label, args.bad)
    with open(out / "rows.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / "tables.md").write_text("\n".join(text))
    print("\n".join(text))
    return 0


def picture(args) -> int:
    """``--picture``: the before/after strip of one sample (front and side of each)."""
    from autorig.pipeline import Pipeline
    from autorig.render import render_strip

    sample = next((s for s in _samples(args) if s.id == args.picture), None)
    if sample is None:
        print(f"calibrate_selfcheck: error: no sample {args.picture!r} in that split", file=sys.stderr)
        return 1
    res = Pipeline(weights=args.weights, threads=1).run((sample.verts, sample.faces), up_axis="Y")
    sc, norm = res.selfcheck, res.normalization
    before = np.asarray(sc.first.unposed.verts) / norm.scale + norm.offset
    e0 = unposed_error(sample, before, sc.first.unposed.bind_joints / norm.scale + norm.offset)
    e1 = unposed_error(sample, res.unposed_verts, res.bind_joints)
    f0, f1 = sc.first.checks.stretched_faces, sc.checks.stretched_faces
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for view in ("front", "side"):
        render_strip(out / f"selfcheck_{args.picture}_{view}.png", [sample.verts, before, res.unposed_verts],
                     sample.faces, view=view,
                     labels=["input", f"first: {f0:.1%} >4x, {e0:.2f} H", f"repaired: {f1:.1%} >4x, {e1:.2f} H"],
                     title=f"{sample.character}: unposed before / after the weight repair")
    print(f"{args.picture}: first {sc.first.verdict.verdict} stretched {f0:.4f} error {e0:.4f}; handed over "
          f"{sc.verdict.verdict} stretched {f1:.4f} error {e1:.4f}; repaired "
          f"{sc.attempts[0]['repaired_vertices']} vertices; self-check {res.timings.get('selfcheck', 0):.2f}s")
    return 0


def handed_over(rows: list[dict], label: str, bad_at: float) -> list[str]:
    """The tables.md section of the rigs handed over (rows' ``final_*`` fields)."""
    bad0 = np.array([float(r["first_error"]) > bad_at for r in rows])
    bad1 = np.array([float(r["final_error"]) > bad_at for r in rows])
    c1 = confusion(bad1, [r["final_verdict"] for r in rows])
    e0 = np.array([float(r["first_error"]) for r in rows])
    e1 = np.array([float(r["final_error"]) for r in rows])
    changed = np.array([r["chosen"] != "first" or int(r["repaired_vertices"]) > 0 for r in rows])
    s0 = np.array([float(r["first_stretched_faces"]) for r in rows])
    s1 = np.array([float(r["final_stretched_faces"]) for r in rows])
    secs = np.array([float(r["selfcheck_s"]) for r in rows])
    tried = np.array([r["tried"] != "first" for r in rows])
    real = np.array([r["kind"] == "real" for r in rows])
    chosen = {}
    for r in rows:
        chosen[r["chosen"]] = chosen.get(r["chosen"], 0) + 1
    return [table_md(f"rig handed over: {label}", c1, bad_at),
            f"rigs changed: {int(changed.sum())} of {len(rows)} (kept: {chosen}); bad first rigs brought to "
            f"<= {bad_at} H: {int((bad0 & ~bad1).sum())} of {int(bad0.sum())}; good first rigs made bad: "
            f"{int((~bad0 & bad1).sum())}; unposed error worse by > 0.01 H: {int((e1 > e0 + 0.01).sum())}, "
            f"better by > 0.01 H: {int((e1 < e0 - 0.01).sum())}", "",
            f"mean unposed error: first {e0.mean():.4f} H, handed over {e1.mean():.4f} H; real characters' poses "
            f"over {bad_at} H: first {np.mean(bad0[real]) if real.any() else float('nan'):.1%}, handed over "
            f"{np.mean(bad1[real]) if real.any() else float('nan'):.1%} (target <= 5%)", "",
            f"poses with <= 0.5% of faces stretched > 4x: first {np.mean(s0 <= 0.005):.1%}, handed over "
            f"{np.mean(s1 <= 0.005):.1%} (target 95%)", "",
            f"self-check seconds per rig (checks, repair, candidates; measured while recording): median "
            f"{np.median(secs):.2f}, mean {secs.mean():.2f}; rigs with a second try: {int(tried.sum())}, their mean "
            f"{secs[tried].mean() if tried.any() else 0:.2f}", ""]


def _first_values(row: dict) -> dict[str, float]:
    """The first rig's check values of a rows.csv row."""
    return {k[6:]: float(v) for k, v in row.items() if k.startswith("first_") and k[6:] not in (
        "verdict", "score", "error") and v not in ("", None)}


def fit_rules(samples: list[tuple[dict, float]], rules, bad_at: float, recall: float, precision: float,
              check_precision: float = 0.4):
    """Knots chosen on (check values, unposed error) pairs, one rule at a time, each on its own side:

    * ``fail_at``: the loosest value past which at least ``precision`` of the rigs are bad (the
      value of a bad rig, at least 2 rigs past it); past every value seen when there is none;
    * ``check_at``: likewise with ``check_precision`` (a rig past it is worth a look), then, while
      fewer than ``recall`` of the bad rigs are called check or failed, the knot whose move to the
      next bad rig's value calls the most bad rigs per good rig newly called ``check``;
    * ``ok``: the good rigs' median, kept short of ``check_at``.
    """
    from autorig.selfcheck.verdict import Rule

    bad = np.array([e > bad_at for _, e in samples])

    def loosest(x, fin, share):
        for t in np.sort(np.unique(x[fin & bad])):
            past = fin & (x >= t)
            if past.sum() >= 2 and bad[past].mean() >= share:
                return float(t)
        return np.inf

    out = []
    for rule in rules:
        s = 1.0 if rule.side == "above" else -1.0
        x = s * np.array([v.get(rule.check, np.nan) for v, _ in samples])      # larger: worse
        fin = np.isfinite(x)
        top = float(np.nanmax(x)) if fin.any() else s * rule.fail
        never = top + max(abs(top), 1.0)          # past every value seen: the rule never fires here
        fail = loosest(x, fin, precision)
        fail = never if not np.isfinite(fail) else fail
        warn = min(loosest(x, fin, check_precision), fail)
        out.append([rule, x, fin, float(warn), float(fail)])
    flagged = np.zeros(len(samples), dtype=bool)
    for _, x, fin, warn, _f in out:
        flagged |= fin & (x >= warn)
    while bad.any() and (flagged & bad).sum() < recall * bad.sum():
        best = None
        for k, (rule, x, fin, warn, fail) in enumerate(out):
            floor = (1.0 if rule.side == "above" else -1.0) * rule.ok
            cand = np.sort(np.unique(x[fin & bad & ~flagged & (x < warn) & (x > floor)]))[::-1]
            for t in cand[:1]:
                new = fin & (x >= t) & ~flagged
                gain = (new & bad).sum() / (1.0 + (new & ~bad).sum())
                if best is None or gain > best[0]:
                    best = (gain, k, float(t))
        if best is None:
            break
        out[best[1]][3] = best[2]
        rule, x, fin, warn, _f = out[best[1]]
        flagged |= fin & (x >= warn)
    rules_out = []
    for rule, x, fin, warn, fail in out:
        s = 1.0 if rule.side == "above" else -1.0
        good = x[fin & ~bad]
        ok = float(np.median(good)) if len(good) else s * rule.ok
        if not warn < fail:     # the rig at the fail knot stays failed: the check knot moves below it
            warn = fail - 1e-6 * max(1.0, abs(fail))
        ok = min(ok, warn - 1e-6 * max(1.0, abs(warn)))
        rules_out.append(Rule(rule.check, rule.side, s * ok, s * warn, s * fail))
    return rules_out


def unposed_error(sample, unposed_verts, bind_joints) -> float:
    """The evaluator's unposed-mesh error (heights) of one rig, as :func:`autorig.evaluate.runner.score`
    computes it, without the other metrics."""
    from autorig.evaluate import metrics as M

    h = sample.height
    return float(M.unposed_error(np.asarray(unposed_verts) / h, sample.rest_verts, np.asarray(bind_joints)[0] / h,
                                 sample.rest_joints[0], 1.0))


def simulate(attempts: list[dict], rules, candidates) -> dict:
    """What the self-check stage hands over under ``rules``, from every attempt's recorded checks
    (``attempts``: as :func:`rig_rows` records them, the pre-repair first rig first), by the stage's
    own choice (:func:`autorig.selfcheck.stage.second_try`) among ``candidates``."""
    from autorig.selfcheck.stage import second_try
    from autorig.selfcheck.verdict import judge

    by = {a["name"]: a for a in attempts}
    first = by["first"]
    pick = second_try(judge(first["checks"], rules), first["checks"], candidates,
                      lambda n: judge(by[n]["checks"], rules) if n in by else None)
    return {"attempt": by[pick.chosen], "verdict": pick.verdict, "tried": pick.tried,
            "seconds": sum(by[n]["seconds"] for n in pick.tried)}


def rig_rows(args, rules) -> list[dict]:
    from autorig.pipeline import Pipeline
    from autorig.selfcheck.stage import Attempt, SelfCheckStage

    class Recording(Pipeline):
        """The pipeline, its self-check trying every candidate and keeping them all."""

        def check(self, prep, sdf, joints, rots, skel, weights, unposed):
            stage = SelfCheckStage.for_joints(self, prep, sdf, self.selfcheck_rules, joints, try_all=True)
            out = stage.run(Attempt("first", joints, rots, skel, weights, unposed))
            self.tried = stage.tried
            return out

    cands = [c for c in args.candidates.split(",") if c] if args.candidates is not None else None
    pipe = Recording(weights=args.weights, threads=1, selfcheck_rules=rules, second_try=True,
                     second_try_candidates=cands)
    rows = []
    samples = _samples(args)
    from autorig.selfcheck.stage import CANDIDATES

    (Path(args.out) / "attempts.jsonl").write_text("")
    for i, s in enumerate(samples):
        t0 = time.perf_counter()
        res = pipe.run((s.verts, s.faces), up_axis="Y")
        sc = res.selfcheck
        norm = res.normalization

        def out(x):
            return np.asarray(x, dtype=np.float64) / norm.scale + norm.offset

        attempts = []
        for k, a in enumerate(pipe.tried):
            attempts.append({"name": "first_raw" if k == 0 else a.name, "checks": a.checks.values(),
                             "error": unposed_error(s, out(a.unposed.verts), out(a.unposed.bind_joints)),
                             "repaired_vertices": a.repaired_vertices, "seconds": a.seconds})
        with open(Path(args.out) / "attempts.jsonl", "a") as fh:
            fh.write(json.dumps({"id": s.id, "kind": s.source_kind, "attempts": attempts}) + "\n")
        cands = [c for c in args.candidates.split(",") if c] if args.candidates is not None else list(CANDIDATES)
        sim = simulate(attempts[1:], rules, cands)
        first = sc.first
        e0 = attempts[0]["error"]
        e1 = sim["attempt"]["error"]
        sc_final_verdict, sc_final_score, chosen = sim["verdict"].verdict, sim["verdict"].score, sim["attempt"]["name"]
        row = {"id": s.id, "character": s.character, "kind": s.source_kind,
               "first_verdict": first.verdict.verdict, "first_score": round(first.verdict.score, 4),
               "first_error": round(e0, 5),
               "final_verdict": sc_final_verdict, "final_score": round(sc_final_score, 4),
               "final_error": round(e1, 5), "chosen": chosen,
               "repaired_vertices": sim["attempt"]["repaired_vertices"],
               "tried": "+".join(sim["tried"]),
               "selfcheck_s": round(sim["seconds"], 3),
               "total_s": round(time.perf_counter() - t0, 3),
               "final_stretched_faces": sim["attempt"]["checks"]["stretched_faces"]}
        row.update({f"first_{k}": v for k, v in first.checks.values().items()})
        rows.append(row)
        print(f"{i + 1}/{len(samples)} {s.id}: first {row['first_verdict']} {row['first_error']:.3f} -> "
              f"{row['final_verdict']} {row['final_error']:.3f} ({row['chosen']}, {row['selfcheck_s']:.1f}s)",
              flush=True)
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
