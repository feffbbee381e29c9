#!/usr/bin/env python
"""Choose JointNet's heatmap decoder on the validation split and store it in the checkpoint.

    python scripts/tune_decoder.py --checkpoint runs/jointnet/best.pt runs/jointnet/last.pt \
        --data datasets/cpu --out runs/jointnet/tuned.pt [--samples 64] [--split val] \
        [--facing runs/facingnet/best.pt]

Runs the network once per validation pose (plain, and averaged over the 8 grid
symmetries: ``decode.tta``), then scores every decoder setting in a small grid
(per-heatmap argmax, and the skeleton decoder of autorig/models/joint_decode.py with a
few weights for the bone-length prior and the facing cue) on the cached heatmaps,
prints MPJPE (units of character height) per setting, and writes a copy of the best
checkpoint whose ``config.decode`` is the best setting (the trainer's own best.pt was
chosen with the untuned decoder, so its last.pt can be the better network). Only the
decoder's few numbers are chosen here; the network is untouched, and the test split is
never read. With ``--facing``, FacingNet's facing (autorig/models/facingnet.py) is
computed once per pose too and its weight ``w_facenet`` and the side-keeping reward
``w_side`` join the grid (``FACING_GRID``); the pipeline uses it when the weights folder
holds that ``facingnet.pt``. ``--facing --cross`` tunes ``w_cross``, the cost of a limb pair whose
chains swap sides part-way along, against ``w_facenet`` (``CROSS_GRID``); ``--facing --elbow``
tunes ``w_elbow``, the elbow cue of the side vote, and ``centre_voxels`` against ``w_len``
(``ELBOW_GRID``). With ``--facing --height`` the grid is ``HEIGHT_GRID``: the weight
of the joint-height prior ``w_height`` (measured on the training split of ``--data`` when the
checkpoint has none). ``--facing --descent`` starts from the checkpoint's own decoder and moves one setting at a
time through ``DESCENT_GRID`` (coordinate descent, at most ``--rounds`` passes): a move is
kept only if it lowers the mean of the kinds' means by at least ``--min-gain`` and worsens
neither half of the characters (each kind's characters, sorted by shard name, dealt
alternately into two halves), so a setting that helps a few characters and hurts the others
is not taken. ``--tta off`` skips the 8-view settings (and their 8 forward passes).
The tuning data's manifest hash is recorded as ``tuned_data_manifest_hash``.

Anny bodies and real characters are scored apart (``--samples`` poses of each kind, spread
evenly over its poses) and a setting is chosen on the mean of the kinds' means, so the
few real validation characters count as much as the many anny bodies. Joints a rule
placed (shard ``joint_placed``) are left out of the MPJPE.
"""
from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

GRID = {"w_len": (1.0, 3.0, 10.0), "w_face": (0.0, 3.0, 10.0, 30.0), "w_overlap": (5.0,), "k": (4,)}
#: the grid with --facing: FacingNet's weight against the knee/toe cue, and the side-keeping
#: reward of the limb pairing (autorig/models/joint_decode.py), on a smaller grid of the others
#: (w_face 10 beat 3 at every other setting in a first run of this grid) to keep the run short
FACING_GRID = {"w_len": (1.0, 3.0), "w_face": (10.0,), "w_overlap": (5.0,), "k": (4,),
               "w_facenet": (0.0, 1.0, 3.0), "w_side": (0.0, 3.0)}
#: the grid with --facing --height: the joint-height prior's weight (autorig/models/joint_decode.py,
#: ``height_prior``) on the facing settings the refine stage chose (w_len 3 beat 1 there)
HEIGHT_GRID = {"w_len": (3.0,), "w_face": (10.0,), "w_overlap": (5.0,), "k": (4,),
               "w_facenet": (1.0, 3.0), "w_side": (0.0, 3.0), "w_height": (0.0, 0.5, 1.0, 2.0)}
#: the grid with --facing --cross: the cost of a limb pair that swaps sides part-way along
#: (``w_cross``) against FacingNet's weight, on the settings the weld stage chose
CROSS_GRID = {"w_len": (3.0,), "w_face": (10.0,), "w_overlap": (5.0,), "k": (4,), "w_side": (3.0,),
              "w_height": (0.5,), "w_facenet": (3.0, 5.0, 10.0), "w_cross": (0.0, 3.0, 10.0, 30.0)}
#: the grid with --facing --elbow: the elbow cue's weight in the side vote (forearms bend forward)
#: and centring the limb joints in their cross-sections (``centre_voxels``,
#: autorig/models/joint_decode.py) against the bone-length prior's weight, which the earlier
#: stages had fixed at 3 (an ad hoc sweep on cached heatmaps with the two new terms on gave 0.0504,
#: 0.0499, 0.0495, 0.0503, 0.0510 at w_len 0.1, 0.2, 0.3, 0.5, 1), on the cross stage's other
#: settings (w_facenet 10 beat 5 and 15 with the elbow cue in a first run of this grid)
ELBOW_GRID = {"w_len": (0.2, 0.3, 0.5, 1.0, 3.0), "w_face": (10.0,), "w_overlap": (5.0,), "k": (4,),
              "w_side": (3.0,), "w_height": (0.5,), "w_cross": (30.0,), "w_facenet": (10.0,),
              "w_elbow": (0.0, 5.0, 10.0, 20.0), "centre_voxels": (0.0, 1.5)}

#: the alternatives --descent tries for each setting, one setting at a time (the current value is
#: skipped); the terms the stages before tuned with the bone-length prior at 3, now 0.3
DESCENT_GRID = {"w_len": (0.2, 0.3, 0.5), "w_overlap": (1.0, 2.0, 5.0, 10.0), "w_side": (0.0, 1.5, 3.0, 6.0),
                "w_height": (0.0, 0.25, 0.5, 1.0), "w_cross": (10.0, 30.0, 60.0), "w_face": (5.0, 10.0, 20.0),
                "w_facenet": (5.0, 10.0, 20.0), "w_elbow": (5.0, 10.0, 20.0), "k": (3, 4, 6),
                "centre_voxels": (1.0, 1.5, 2.0), "std_floor": (0.08, 0.12, 0.2)}


def halves_of(chars: list[str], kinds: list[str]) -> np.ndarray:
    """(N,) 0/1: each kind's characters, sorted, dealt alternately into two halves."""
    half = {}
    for kind in sorted(set(kinds)):
        for i, c in enumerate(sorted({c for c, k in zip(chars, kinds) if k == kind})):
            half[(kind, c)] = i % 2
    return np.array([half[(k, c)] for c, k in zip(chars, kinds)], dtype=np.int64)


def kinds_mean(err: np.ndarray, kinds: np.ndarray, sel: np.ndarray | None = None) -> float:
    """Mean over source kinds of the kind's mean error (over ``sel`` only, when given)."""
    sel = np.ones(len(err), dtype=bool) if sel is None else sel
    if not sel.any():
        return float("nan")
    return float(np.mean([err[sel & (kinds == k)].mean() for k in np.unique(kinds[sel])]))


def coordinate_descent(score, start: dict, grid: dict, halves: np.ndarray, kinds: np.ndarray,
                       min_gain: float = 3e-4, rounds: int = 3, log=print) -> tuple[dict, np.ndarray]:
    """Move one setting at a time while it helps the whole set and neither half.

    Args:
        score: ``cfg -> (N,) per-pose errors``; start: the decoder config to start from;
        grid: ``{setting: alternatives}``; halves, kinds: (N,) per pose.
    Returns:
        (the chosen config, its (N,) errors).
    """
    cur, err = dict(start), score(start)
    def report(e):
        return kinds_mean(e, kinds), [kinds_mean(e, kinds, halves == h) for h in (0, 1)]
    m, hs = report(err)
    log(f"start: {m:.4f} (halves {hs[0]:.4f} / {hs[1]:.4f})")
    for r in range(rounds):
        moved = False
        for key, values in grid.items():
            best = None
            for v in values:
                if cur.get(key) == v:
                    continue
                e = score({**cur, key: v})
                m2, hs2 = report(e)
                log(f"round {r + 1}: {key}={v}: {m2:.4f} (halves {hs2[0]:.4f} / {hs2[1]:.4f})")
                # a half with no poses (a single character of each kind) does not vote
                if (m2 <= m - min_gain and all(not b > a for a, b in zip(hs, hs2))
                        and (best is None or m2 < best[0])):
                    best = (m2, v, e, hs2)
            if best is not None:
                m, v, err, hs = best
                cur[key] = v
                moved = True
                log(f"round {r + 1}: keep {key}={v}: {m:.4f}")
        if not moved:
            break
    return cur, err


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, nargs="+",
                    help="one or more JointNet checkpoints (e.g. best.pt last.pt): the best on the split is kept")
    ap.add_argument("--data", required=True, help="dataset root (its validation split is read)")
    ap.add_argument("--split", default="val")
    ap.add_argument("--samples", type=int, default=64,
                    help="poses per source kind (anny, real), spread evenly over that kind's poses")
    ap.add_argument("--out", required=True, help="where the tuned checkpoint is written")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--facing", default=None, help="a FacingNet checkpoint whose facing the decoder may use")
    ap.add_argument("--height", action="store_true",
                    help="with --facing: tune the joint-height prior's weight (HEIGHT_GRID); a checkpoint "
                         "without that prior gets it measured on the training split of --data")
    ap.add_argument("--cross", action="store_true",
                    help="with --facing: tune the limb-crossing cost against FacingNet's weight (CROSS_GRID; "
                         "includes the joint-height prior, measured as with --height when missing)")
    ap.add_argument("--elbow", action="store_true",
                    help="with --facing: tune the elbow cue's weight and centring the limb joints against "
                         "the bone-length prior's weight (ELBOW_GRID; includes the height prior as --cross)")
    ap.add_argument("--descent", action="store_true",
                    help="with --facing: coordinate descent from the checkpoint's own decoder over DESCENT_GRID")
    ap.add_argument("--rounds", type=int, default=3, help="--descent: passes over the settings at most")
    ap.add_argument("--min-gain", type=float, default=3e-4,
                    help="--descent: the least drop of the kinds' mean MPJPE a move must bring")
    ap.add_argument("--tta", choices=("both", "off", "on"), default="both",
                    help="decoder settings with 8-view averaging off, on or both (on costs 8 forward passes)")
    args = ap.parse_args(argv)

    import torch

    from autorig.errors import AutorigError
    from autorig.models import load_model
    from autorig.models.joint_decode import DecodeParams, decode_joints, prior_from_shards
    from autorig.models.jointnet import tta_logits
    from autorig.train.checkpoint import load_checkpoint, manifest_hash, save_checkpoint
    from autorig.train.datasets import KIND_NAMES, JointNetDataset, list_shards, spread_per_kind

    torch.set_num_threads(args.threads)
    facing_net = None
    if args.facing:
        from autorig.models import load_facingnet
        from autorig.models.facingnet import facing_from_sdf

        facing_net = load_facingnet(args.facing)
    flag = next((f"--{name}" for name in ("descent", "elbow", "cross", "height") if getattr(args, name)), None)
    if flag and facing_net is None:
        print(f"tune_decoder: error: {flag} needs --facing", file=sys.stderr)
        return 1
    if sum((args.descent, args.elbow, args.cross, args.height)) > 1:
        print("tune_decoder: error: --descent, --elbow, --cross and --height each choose their own grid; give one",
              file=sys.stderr)
        return 1
    grids = {"--descent": DESCENT_GRID, "--elbow": ELBOW_GRID, "--cross": CROSS_GRID, "--height": HEIGHT_GRID}
    grid = grids.get(flag, FACING_GRID) if facing_net is not None else GRID
    ttas = {"both": (False, True), "off": (False,), "on": (True,)}[args.tta]

    def tune(path: str):
        """Best (val MPJPE, decode config, checkpoint state) for one checkpoint."""
        state = load_checkpoint(path, net="jointnet")
        model = load_model(state)
        base = dict(model.decode)
        if base.get("canonical"):
            # a labelled-sides network is read by argmax in its canonical turn: no skeleton decoder to tune
            raise AutorigError(f"{path}: a labelled-sides JointNet (decode.canonical) has no decoder to tune")
        R = int(model.hparams["resolution"])
        shards = list_shards(args.data, args.split)
        ds = JointNetDataset(shards, resolution=R,
                             clip_voxels=float(model.hparams.get("clip_voxels", 8.0)))
        if "prior" not in base:
            # checkpoints from before the skeleton decoder: measure the prior as the trainer would
            base["prior"] = prior_from_shards(list_shards(args.data, "train"))
            print("no bone-length prior in the checkpoint: measured on the training split of --data")
        elif flag and not base["prior"].get("height_cost"):
            # the checkpoint's own bone lengths stay; only the joint heights are measured
            base["prior"] = {**base["prior"],
                             "height_cost": prior_from_shards(list_shards(args.data, "train"))["height_cost"]}
            print("no joint-height prior in the checkpoint: measured on the training split of --data")

        # -------------------------------------------------------------- heatmaps, once
        cache = []
        picks = spread_per_kind([ds.kinds[s] for s, _ in ds.index], args.samples)
        for i in picks:
            b = ds[int(i)]
            x = torch.from_numpy(b["input"])[None]
            with torch.inference_mode():
                logits = {t: (tta_logits(model, x) if t else model(x)[-1]) for t in ttas}
                facing = (None if facing_net is None else
                          facing_from_sdf(facing_net, torch.from_numpy(b["sdf"])[None], float(b["voxel_size"])))
            cache.append((logits, facing, torch.from_numpy(b["sdf"])[None], b["origin"][None].astype(np.float64),
                          np.array([float(b["voxel_size"])]), b["joints"].astype(np.float64), float(b["height"]),
                          b["joint_mask"].astype(bool), KIND_NAMES[int(b["kind"])]))
        kinds = np.array([c[-1] for c in cache])
        chars = [Path(shards[ds.index[int(i)][0]]).stem for i in picks]   # the builder: a shard per character

        def errors(cfg: dict) -> np.ndarray:
            """(N,) MPJPE / height of every cached pose."""
            out = []
            for lg, facing, sdf, org, vs, gt, h, keep, kind in cache:
                e = np.linalg.norm(decode_joints(lg[bool(cfg.get("tta"))], sdf, org, vs, R, cfg, facing=facing)[0] - gt,
                                   axis=-1)
                out.append(float(e[keep].mean() / h))
            return np.asarray(out)

        def by_kind(err: np.ndarray) -> tuple[float, dict[str, float]]:
            """(mean of the kinds' means, {kind: mean MPJPE})."""
            return kinds_mean(err, kinds), {k: float(err[kinds == k].mean()) for k in sorted(set(kinds))}

        def mpjpe(cfg: dict) -> tuple[float, dict[str, float]]:
            return by_kind(errors(cfg))

        if args.descent:
            tta = bool(base.get("tta", False))
            # settings the checkpoint leaves at the decoder's defaults start there (centring: off)
            dflt = DecodeParams()
            start = {**{k: getattr(dflt, k, 0.0) for k in grid}, **base, "method": "skeleton",
                     "tta": tta if tta in ttas else ttas[0]}
            cfg, err = coordinate_descent(errors, start, grid, halves_of(chars, list(kinds)), kinds,
                                          min_gain=args.min_gain, rounds=args.rounds,
                                          log=lambda line: print(f"{path}: {line}", flush=True))
            m, means = by_kind(err)
            return m, cfg, state, len(cache), means

        # -------------------------------------------------------------- grid
        sym = bool(state["config"].get("loss", {}).get("symmetric_pairs", False))
        settings = []
        for tta in ttas:
            if not sym:   # argmax cannot name a symmetric net's sides
                settings.append({**base, "method": "argmax", "tta": tta})
            for values in itertools.product(*grid.values()):
                settings.append({**base, "method": "skeleton", "tta": tta, **dict(zip(grid, values))})
        results = []
        for cfg in settings:
            m, means = mpjpe(cfg)
            results.append((m, cfg, means))
            shown = {k: cfg[k] for k in ("method", "tta", *grid) if cfg["method"] == "skeleton" or k in ("method", "tta")}
            per = "  ".join(f"{k} {v:.4f}" for k, v in means.items())
            print(f"{path}: {m:.4f} ({per})  {shown}", flush=True)
        m, cfg, means = min(results, key=lambda r: r[0])
        return m, cfg, state, len(cache), means

    try:
        tuned = [(path, *tune(path)) for path in args.checkpoint]
    except AutorigError as e:
        print(f"tune_decoder: error: {e}", file=sys.stderr)
        return 1
    path, best_m, best_cfg, state, n, means = min(tuned, key=lambda t: t[1])
    for p, m, *_, mk in tuned:
        print(f"{p}: best {m:.4f} (" + ", ".join(f"{k} {v:.4f}" for k, v in mk.items()) + ")")
    state["config"]["decode"] = best_cfg
    state.setdefault("metrics", {})["val_mpjpe_tuned_decoder"] = best_m  # the mean of the kinds' means
    for k, v in means.items():
        state["metrics"][f"val/{k}/mpjpe_tuned_decoder"] = v
    state["tuned_from"] = str(path)
    # the decoder's numbers (and a height prior it measured) come from this data, which may not be
    # the network's training data (data_manifest_hash)
    state["tuned_data_manifest_hash"] = manifest_hash(args.data)
    out = save_checkpoint(args.out, state)
    print(f"chose {path}: {best_m:.4f} (mean over source kinds: "
          + ", ".join(f"{k} {v:.4f}" for k, v in means.items()) + f") on {n} {args.split} poses -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
