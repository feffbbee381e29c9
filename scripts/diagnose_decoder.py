#!/usr/bin/env python
"""Where JointNet's joint error comes from: the heatmaps, the decoder's choice, or the sides.

    python scripts/diagnose_decoder.py --checkpoint autorig/weights/jointnet.pt \
        --facing autorig/weights/facingnet.pt --data datasets/cpu_real [--split val] \
        [--samples 300] [--out report.json]

For ``--samples`` poses of each source kind (anny, real; spread evenly), the network runs once
and its heatmaps are decoded with the checkpoint's own decoder settings. Per kind and per
character it prints:

- ``mpjpe``: the decoded joints' error (units of character height; joints a rule placed are
  left out, as everywhere);
- ``oracle``: the error if every joint took the best of the ``k`` peaks of its own heatmap and
  of its mirror partner's (the decoder's candidates): what a perfect choice could reach;
- ``true_facing``: the error decoded with the true facing given instead of the cues (only for
  a decoder that reads a facing): what a perfect side vote could reach;
- ``agree_*``: how often each side cue, read from the decoded joints (knees bent forward, toes
  forward, forearms bent forward) or from FacingNet, agrees with the true facing;
- ``limbs``: per limb joint (knee, ankle, elbow, wrist) the share more than 0.1 of the height
  off, split into ``swap`` (on the mirror-image joint, its partner right), ``dup`` (both
  sides on one joint) and ``elsewhere``.

It changes nothing; the test split is never needed (``--split`` any). ``--out`` writes the
figures as JSON. Errors print one line and exit 1.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

FAR, NEAR = 0.1, 0.05                     # of the height: "off", and "on that joint"
LIMB_JOINTS = ("Leg", "Foot", "ForeArm", "Hand")


def side_cues(pred: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The decoder's facing cues read from decoded joints (22, 3), apart: ({knee, toe, elbow}:
    (3,) each perpendicular to the torso axis, (3,) the unit torso axis)."""
    from autorig.models.joint_decode import LIMBS, _TORSO, _elbow_cue, _facing_cue

    up = pred[_TORSO[1]] - pred[_TORSO[0]]
    up = up / max(np.linalg.norm(up), 1e-9)
    legs = np.stack([pred[list(LIMBS["LeftLeg"])], pred[list(LIMBS["RightLeg"])]])
    flat = legs.copy()
    flat[:, 3] = flat[:, 2]                     # toes on the ankles: the knee/toe cue's knee part alone
    knee = _facing_cue(flat, up)
    arms = np.stack([pred[list(LIMBS["LeftArm"])], pred[list(LIMBS["RightArm"])]])
    return {"knee": knee, "toe": _facing_cue(legs, up) - knee, "elbow": _elbow_cue(arms, up)}, up


def limb_outcomes(pred: np.ndarray, gt: np.ndarray, h: float, keep: np.ndarray) -> list[tuple[str, str]]:
    """(limb joint, ok | swap | dup | elsewhere) for both sides of every limb joint kept."""
    from autorig.skeleton import JOINT_INDEX as J

    out = []
    for part in LIMB_JOINTS:
        L, R = J["Left" + part], J["Right" + part]
        for a, b in ((L, R), (R, L)):
            if not keep[a]:
                continue
            if np.linalg.norm(pred[a] - gt[a]) / h <= FAR:
                k = "ok"
            elif np.linalg.norm(pred[a] - gt[b]) / h < NEAR:
                k = "dup" if np.linalg.norm(pred[b] - gt[b]) / h < NEAR else "swap"
            else:
                k = "elsewhere"
            out.append((part, k))
    return out


def summarise(rows: list[dict]) -> dict:
    """The mean figures of a group of per-pose rows."""
    out = {"poses": len(rows)}
    for key in ("mpjpe", "oracle", "true_facing"):
        v = [r[key] for r in rows if r.get(key) is not None]
        if v:
            out[key] = float(np.mean(v))
    for cue in ("knee", "toe", "elbow", "facingnet"):
        v = [r["agree"][cue] for r in rows if cue in r["agree"]]
        if v:
            out[f"agree_{cue}"] = float(np.mean(v))
    limbs = {}
    for part in LIMB_JOINTS:
        ks = [k for r in rows for p, k in r["limbs"] if p == part]
        if ks:
            limbs[part] = {k: ks.count(k) / len(ks) for k in ("swap", "dup", "elsewhere")}
    out["limbs"] = limbs
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="a JointNet checkpoint (its config.decode is used)")
    ap.add_argument("--facing", default=None, help="the FacingNet checkpoint the decoder reads (as the pipeline)")
    ap.add_argument("--data", required=True, help="dataset root")
    ap.add_argument("--split", default="val")
    ap.add_argument("--samples", type=int, default=300, help="poses per source kind, spread evenly")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)

    import torch
    import torch.nn.functional as F

    from autorig.errors import AutorigError
    from autorig.models import load_model
    from autorig.models.jointnet import facing_target
    from autorig.models.joint_decode import decode_joints, decode_params, heatmap_peaks
    from autorig.models.jointnet import heatmap_spec, occupancy_mask, tta_logits
    from autorig.skeleton import FLIP_PERMUTATION
    from autorig.train.checkpoint import load_checkpoint
    from autorig.train.datasets import KIND_NAMES, JointNetDataset, list_shards, spread_per_kind

    torch.set_num_threads(args.threads)
    try:
        state = load_checkpoint(args.checkpoint, net="jointnet")
        model = load_model(state)
        dec = dict(model.decode)
        if dec.get("canonical"):
            raise AutorigError("a labelled-sides JointNet (decode.canonical) is read by argmax in its canonical "
                               "turn: this diagnosis of the skeleton decoder does not apply")
        facing_net = None
        if args.facing:
            from autorig.models import load_facingnet
            from autorig.models.facingnet import facing_from_sdf

            facing_net = load_facingnet(args.facing)
        shards = list_shards(args.data, args.split)
        if not shards:
            raise AutorigError(f"no shards in {args.data}/{args.split}")
    except (AutorigError, OSError, ValueError) as e:
        print(f"diagnose_decoder: error: {e}", file=sys.stderr)
        return 1
    R = int(model.hparams["resolution"])
    ds = JointNetDataset(shards, resolution=R, clip_voxels=float(model.hparams.get("clip_voxels", 8.0)))
    skeleton = dec.get("method") == "skeleton"
    k = int(decode_params({x: v for x, v in dec.items() if x not in ("method", "margin_voxels")}).k) if skeleton else 1
    reads_facing = skeleton and facing_net is not None and bool(dec.get("w_facenet") or dec.get("w_side"))
    # the true facing outvotes every cue: the side vote as good as it can be
    true_cfg = {**dec, "w_facenet": 1000.0, "w_face": 0.0, "w_elbow": 0.0}
    flip = list(FLIP_PERMUTATION)

    picks = spread_per_kind([ds.kinds[s] for s, _ in ds.index], args.samples)
    rows = []
    for i in picks:
        b = ds[i]
        s, _ = ds.index[i]
        x = torch.from_numpy(b["input"])[None]
        sdf = torch.from_numpy(b["sdf"])[None]
        org, vs = b["origin"][None].astype(np.float64), np.array([float(b["voxel_size"])])
        gt, h, keep = b["joints"].astype(np.float64), float(b["height"]), b["joint_mask"].astype(bool)
        with torch.inference_mode():
            logits = tta_logits(model, x) if dec.get("tta") else model(x)[-1]
            facing = facing_from_sdf(facing_net, sdf, float(b["voxel_size"])) if reads_facing else None
        pred = decode_joints(logits, sdf, org, vs, R, dec, facing=facing)[0]
        err = np.linalg.norm(pred - gt, axis=-1) / h
        # the decoder's candidates: k peaks of each heatmap, and of its mirror partner's
        logp = F.logsigmoid(logits.float()).numpy()[0]
        mask = occupancy_mask(sdf, torch.as_tensor(vs, dtype=sdf.dtype), float(dec.get("margin_voxels", 1.0)))[0].numpy()
        pk, sc = heatmap_peaks(logp, mask, k)
        cand = np.asarray(heatmap_spec(org[0], vs[0], R).grid_to_world(pk.reshape(-1, 3).astype(np.float64))).reshape(pk.shape)
        valid = sc > -1e5
        own = np.where(valid, np.linalg.norm(cand - gt[:, None], axis=-1), np.inf)
        partner = np.where(valid[flip], np.linalg.norm(cand[flip] - gt[:, None], axis=-1), np.inf)
        oracle = np.minimum(own.min(1), partner.min(1)) / h
        t = facing_target(torch.from_numpy(gt)[None]).numpy()[0]
        cues, up = side_cues(pred)
        if facing is not None:
            cues["facingnet"] = facing.numpy()[0].astype(np.float64)
        tp = t - np.dot(t, up) * up
        agree = {c: float(np.dot(v - np.dot(v, up) * up, tp) > 0) for c, v in cues.items() if np.linalg.norm(v) > 1e-9}
        row = {"kind": KIND_NAMES[int(b["kind"])], "character": ds.characters[s],
               "mpjpe": float(err[keep].mean()), "oracle": float(oracle[keep].mean()), "agree": agree,
               "limbs": limb_outcomes(pred, gt, h, keep), "true_facing": None}
        if reads_facing:
            tf = decode_joints(logits, sdf, org, vs, R, true_cfg, facing=torch.from_numpy(t[None]).float())[0]
            row["true_facing"] = float((np.linalg.norm(tf - gt, axis=-1) / h)[keep].mean())
        rows.append(row)

    groups = defaultdict(list)
    for r in rows:
        groups[("kind", r["kind"])].append(r)
        groups[("character", r["character"])].append(r)
    report = {"checkpoint": str(args.checkpoint), "facing": args.facing, "data": str(args.data), "split": args.split,
              "k": k, "kinds": {}, "characters": {}}
    for (level, name), rs in sorted(groups.items()):
        report["kinds" if level == "kind" else "characters"][name] = summarise(rs)

    def line(name, f):
        lim = " ".join(f"{p} {100 * sum(f['limbs'][p].values()):.0f}% (swap {100 * f['limbs'][p]['swap']:.0f}, "
                       f"elsewhere {100 * f['limbs'][p]['elsewhere']:.0f})" for p in f["limbs"])
        agr = " ".join(f"{c} {100 * f['agree_' + c]:.0f}%" for c in ("knee", "toe", "elbow", "facingnet")
                       if "agree_" + c in f)
        tf = f" true facing {f['true_facing']:.4f}" if "true_facing" in f else ""
        return (f"{name:44s} {f['poses']:4d} poses  mpjpe {f['mpjpe']:.4f} oracle {f['oracle']:.4f}{tf} | "
                f"cues agree: {agr} | far limb joints: {lim}")

    for name, f in report["kinds"].items():
        print(line(name, f))
    for name, f in report["characters"].items():
        print(line(name, f))
    if args.out:
        from autorig.io.atomic import atomic_write_text

        atomic_write_text(args.out, json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
