#!/usr/bin/env python
"""SkinNet's inputs from JointNet's own predictions, for every pose of a split.

    python scripts/predicted_features.py --predictions runs/jointnet/pred_train.npz \
        --data datasets/cpu_real --split train --out runs/jointnet/features_train [--part I/K]

At inference SkinNet's bone distances come from predicted joints, not the ground truth
the shards store; on the real-character validation poses that difference alone cost its
precision / recall about 14 / 17 points (93 / 81 with ground-truth joints, 79 / 64 through
the pipeline). This writes, per training character, the predicted joints
(``predict_joints.py``'s file) and the volumetric geodesic bone distances measured from
them on the shard's own posed mesh and SDF (``autorig.geometry.geodesic.bone_distances``,
the pipeline's function), as ``OUT/<character>.npz`` with ``joints`` (P, 22, 3) float32 and
``bone_dist`` (P, V, 26) float16. ``configs/skinnet.yaml``'s ``augment.predicted_features``
reads the folder: SkinNet then learns to weight the mesh from the joints it will be given.

Resumable: each character is written atomically as soon as it is done and a rerun skips
it; ``--part I/K`` splits the characters over K processes. ``OUT/provenance.json`` names the
predictions file (and its SHA-256), the split and the dataset's manifest hash; a run with other
predictions or data into the same folder is refused rather than mixed. No pickle anywhere.
"""
from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--predictions", required=True, help="predict_joints.py's .npz for this split")
    ap.add_argument("--data", required=True, help="dataset root")
    ap.add_argument("--split", default="train")
    ap.add_argument("--out", required=True, help="the folder to write")
    ap.add_argument("--part", default=None, metavar="I/K",
                    help="only every K-th shard from the I-th (0-based), for K parallel processes")
    ap.add_argument("--limit", type=int, default=None, help="only the first N shards (smoke runs)")
    args = ap.parse_args(argv)

    from tqdm import tqdm

    from autorig.errors import AutorigError
    from autorig.geometry.geodesic import bone_distances
    from autorig.geometry.voxel import GridSpec, SDFGrid
    from autorig.io.atomic import atomic_write_bytes, atomic_write_text
    from autorig.train.checkpoint import manifest_hash
    from autorig.train.datasets import list_shards, predicted_feature_path, read_shard, shard_part

    try:
        shards = list_shards(args.data, args.split)
        with np.load(args.predictions, allow_pickle=False) as z:
            preds = {k: z[k] for k in z.files}
        shards = shard_part(shards[: args.limit] if args.limit else shards, args.part)
        # every pose must have its prediction before anything is written
        chars = []
        for shard in shards:
            d = read_shard(shard, ("character", "joints"))
            char = str(d["character"]) if "character" in d else Path(shard).stem
            if char not in preds or len(preds[char]) != len(d["joints"]):
                raise AutorigError(f"{args.predictions} has no predictions for all {len(d['joints'])} poses of "
                                   f"{char}; rerun predict_joints.py for this dataset")
            chars.append(char)
        provenance = {"predictions": str(args.predictions), "split": args.split,
                      "predictions_sha256": hashlib.sha256(Path(args.predictions).read_bytes()).hexdigest(),
                      "data_manifest_hash": manifest_hash(args.data)}
        prov_path = Path(args.out) / "provenance.json"
        if prov_path.exists():
            old = json.loads(prov_path.read_text())
            if any(old.get(k) != provenance[k] for k in ("predictions_sha256", "data_manifest_hash", "split")):
                raise AutorigError(f"{args.out} holds features of other predictions or data "
                                   f"({old.get('predictions')}, split {old.get('split')}); use another folder")
    except (AutorigError, OSError, ValueError) as e:
        print(f"predicted_features: error: {e}", file=sys.stderr)
        return 1
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(prov_path, json.dumps(provenance, indent=1))
    done = 0
    for shard, char in tqdm(list(zip(shards, chars)), desc=f"features {args.split}", unit="shard"):
        path = predicted_feature_path(out, char)
        if path.exists():
            continue
        d = read_shard(shard, ("verts", "sdf", "grid_origin", "voxel_size"))
        joints = preds[char].astype(np.float32)
        bd = np.zeros(d["verts"].shape[:2] + (26,), np.float16)
        for p in range(len(joints)):
            sdf = d["sdf"][p].astype(np.float32)
            spec = GridSpec(origin=d["grid_origin"][p].astype(np.float64), voxel_size=float(d["voxel_size"][p]),
                            resolution=sdf.shape[0])
            bd[p] = bone_distances(d["verts"][p].astype(np.float64), SDFGrid(values=sdf, spec=spec),
                                   joints[p].astype(np.float64))
        buf = io.BytesIO()
        np.savez(buf, joints=joints, bone_dist=bd)
        atomic_write_bytes(path, buf.getvalue())
        done += 1
    print(f"predicted_features: {done} characters written to {out} ({len(shards) - done} already there)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
