#!/usr/bin/env python
"""Write JointNet's own predictions for every pose of a split, for RotNet and SkinNet training.

    python scripts/predict_joints.py --checkpoint runs/jointnet/tuned.pt --data datasets/cpu_real \
        --split train --out runs/jointnet/pred_train.npz [--facing runs/facingnet/best.pt] [--tta] [--threads 1]

The output is an ``.npz`` of ``{character_id: (P, 22, 3) float32}`` in the shards' own
(normalised network) frame, which is what ``configs/rotnet.yaml``'s
``augment.predictions`` reads: RotNet then learns from JointNet's real errors (a wrong
limb, a swapped side) rather than only from Gaussian noise. The decoder is the one
stored in the checkpoint (``tune_decoder.py`` writes it), so the errors are those the
pipeline makes.

Resumable: each shard's predictions go to ``OUT.parts/<character>.npy`` as soon as they
are done (atomic writes), a rerun skips finished shards, and the ``.npz`` is assembled
once every shard of the split is done. No pickle anywhere.
"""
from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="a JointNet checkpoint (tuned.pt: its decoder is used)")
    ap.add_argument("--data", required=True, help="dataset root")
    ap.add_argument("--split", default="train")
    ap.add_argument("--out", required=True, help="the .npz to write")
    ap.add_argument("--tta", action="store_true",
                    help="force 8-view averaging on (default: as the checkpoint's decoder says)")
    ap.add_argument("--no-tta", action="store_true", help="force 8-view averaging off (about 3x faster)")
    ap.add_argument("--facing", default=None,
                    help="a FacingNet checkpoint: its facing names the sides (as the pipeline does when the "
                         "weights folder holds facingnet.pt)")
    ap.add_argument("--part", default=None, metavar="I/K",
                    help="only every K-th shard from the I-th (0-based): run K processes with 0/K .. K-1/K, "
                         "then once without --part to assemble the .npz")
    ap.add_argument("--limit", type=int, default=None, help="only the first N shards (smoke runs)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)

    import torch
    from tqdm import tqdm

    from autorig.errors import AutorigError
    from autorig.io.atomic import atomic_write_bytes
    from autorig.models import load_model
    from autorig.models.joint_decode import decode_joints
    from autorig.models.jointnet import read_logits
    from autorig.train.checkpoint import load_checkpoint
    from autorig.train.datasets import JointNetDataset, list_shards, read_shard, safe_name, shard_part

    torch.set_num_threads(args.threads)
    try:
        state = load_checkpoint(args.checkpoint, net="jointnet")
        shards = list_shards(args.data, args.split)
        if not shards:
            raise AutorigError(f"no {args.split} shards under {args.data}")
    except (AutorigError, OSError) as e:
        print(f"predict_joints: error: {e}", file=sys.stderr)
        return 1
    shards = shards[: args.limit] if args.limit else shards
    try:
        todo = shard_part(shards, args.part)
    except ValueError as e:
        print(f"predict_joints: error: {e}", file=sys.stderr)
        return 1
    model = load_model(state)
    model.eval()
    decode = dict(model.decode)
    facing_net = None
    if args.facing:
        from autorig.models import load_facingnet
        from autorig.models.facingnet import facing_from_sdf

        facing_net = load_facingnet(args.facing)
    tta = bool(decode.get("tta")) if not (args.tta or args.no_tta) else bool(args.tta)
    decode["tta"] = tta
    if decode.get("canonical") and facing_net is None:
        print("predict_joints: error: this JointNet reads the body turned to face +Z (decode.canonical): "
              "give --facing", file=sys.stderr)
        return 1
    R = int(model.hparams["resolution"])
    out = Path(args.out)
    parts = out.with_name(out.name + ".parts")
    parts.mkdir(parents=True, exist_ok=True)

    errs = []
    def character_of(shard: Path) -> str:
        d = read_shard(shard, ("character",))
        return str(d["character"]) if "character" in d else Path(shard).stem

    for shard in tqdm(todo, desc=f"predict {args.split}", unit="shard"):
        part = parts / f"{safe_name(character_of(shard))}.npy"
        if part.exists():
            continue
        ds = JointNetDataset([shard], resolution=R, clip_voxels=float(model.hparams.get("clip_voxels", 8.0)))
        pred = np.zeros((len(ds), 22, 3), np.float32)
        for i in range(len(ds)):
            b = ds[i]
            x = torch.from_numpy(b["input"])[None]
            with torch.inference_mode():
                facing = (None if facing_net is None else
                          facing_from_sdf(facing_net, torch.from_numpy(b["sdf"])[None], float(b["voxel_size"])))
                logits = read_logits(model, x, decode, facing)
            j = decode_joints(logits, torch.from_numpy(b["sdf"])[None], b["origin"][None].astype(np.float64),
                              np.array([float(b["voxel_size"])]), R, decode, facing=facing)[0]
            pred[i] = j
            errs.append(float(np.linalg.norm(j - b["joints"], axis=-1).mean() / float(b["height"])))
        buf = io.BytesIO()
        np.save(buf, pred, allow_pickle=False)
        atomic_write_bytes(part, buf.getvalue())

    if args.part:
        print(f"predict_joints: part {args.part} done ({len(todo)} shards); run without --part to assemble")
        return 0
    # Assemble only when the whole split is done, so a partial .npz never exists.
    found = {}
    for shard in shards:
        ds_char = character_of(shard)
        part = parts / f"{safe_name(ds_char)}.npy"
        if not part.exists():
            print(f"predict_joints: error: {part} missing; rerun to finish", file=sys.stderr)
            return 1
        found[ds_char] = np.load(part, allow_pickle=False)
    buf = io.BytesIO()
    np.savez(buf, **found)
    atomic_write_bytes(out, buf.getvalue())
    msg = f"; mean MPJPE of this run's new shards {np.mean(errs):.4f}" if errs else ""
    print(f"wrote {out}: {len(found)} characters, {sum(len(v) for v in found.values())} poses, tta={tta}{msg}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
