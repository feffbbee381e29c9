"""scripts/predict_joints.py: JointNet's predictions per shard, in the frame RotNet's dataset reads.

Runs the shipped JointNet (its stored decoder, TTA off for speed; it reads the body turned by the
shipped FacingNet's facing) on small synthetic shards.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _synthetic_shards import make_dataset  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CKPT = REPO / "autorig" / "weights" / "jointnet.pt"
FACING = REPO / "autorig" / "weights" / "facingnet.pt"


def _run(*args):
    return subprocess.run([sys.executable, str(REPO / "scripts" / "predict_joints.py"), *map(str, args)],
                          cwd=REPO, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("pred"), n_train=2, n_val=1, poses=2, resolution=64)


def test_predictions_match_direct_decode_and_resume(synth, tmp_path):
    import torch

    from autorig.models import load_facingnet, load_model
    from autorig.models.facingnet import facing_from_sdf
    from autorig.models.joint_decode import decode_joints
    from autorig.models.jointnet import read_logits
    from autorig.train.checkpoint import load_checkpoint
    from autorig.train.datasets import JointNetDataset, RotNetDataset, list_shards

    out = tmp_path / "pred.npz"
    r = _run("--checkpoint", CKPT, "--facing", FACING, "--data", synth, "--split", "train", "--out", out, "--no-tta")
    assert r.returncode == 0, r.stderr[-2000:]
    with np.load(out, allow_pickle=False) as z:
        pred = {k: z[k] for k in z.files}
    shards = list_shards(synth, "train")
    assert len(pred) == len(shards)

    # The same numbers as decoding the first pose by hand with the checkpoint's decoder.
    model = load_model(load_checkpoint(CKPT))
    R = int(model.hparams["resolution"])
    ds = JointNetDataset(shards[:1], resolution=R, clip_voxels=float(model.hparams.get("clip_voxels", 8.0)))
    b = ds[0]
    dec = {**model.decode, "tta": False}
    with torch.inference_mode():
        facing = facing_from_sdf(load_facingnet(FACING).eval(), torch.from_numpy(b["sdf"])[None],
                                 float(b["voxel_size"]))
        lg = read_logits(model, torch.from_numpy(b["input"])[None], dec, facing)
    j = decode_joints(lg, torch.from_numpy(b["sdf"])[None], b["origin"][None].astype(np.float64),
                      np.array([float(b["voxel_size"])]), R, dec, facing=facing)[0]
    np.testing.assert_allclose(pred[ds.characters[0]][0], j, atol=1e-5)
    assert pred[ds.characters[0]].shape == (2, 22, 3)

    # RotNet's dataset reads the file and uses it in place of noise when drawn.
    rd = RotNetDataset(shards, augment=True, predictions=out, prediction_prob=1.0, flip_prob=0.0, yaw=False)
    assert all(p is not None for p in rd.pred)
    # ... but only on the shards it was made on: another draw of the same characters keeps noise
    part = RotNetDataset(shards, augment=True, predictions=out, prediction_prob=1.0, predicted_shards=shards[:1])
    assert part.pred[0] is not None and all(p is None for p in part.pred[1:])

    # Resume: a deleted npz and one deleted part are rebuilt; the untouched part is reused as is.
    parts = out.with_name(out.name + ".parts")
    files = sorted(parts.glob("*.npy"))
    assert len(files) == len(shards)
    kept_mtime = files[0].stat().st_mtime_ns
    files[1].unlink()
    out.unlink()
    r = _run("--checkpoint", CKPT, "--facing", FACING, "--data", synth, "--split", "train", "--out", out, "--no-tta")
    assert r.returncode == 0, r.stderr[-2000:]
    assert files[0].stat().st_mtime_ns == kept_mtime and files[1].exists()
    with np.load(out, allow_pickle=False) as z:
        for k in z.files:
            np.testing.assert_array_equal(z[k], pred[k])


def test_bad_checkpoint_is_one_line(synth, tmp_path):
    bad = REPO / "autorig" / "weights" / "rotnet.pt"
    r = _run("--checkpoint", bad, "--data", synth, "--out", tmp_path / "x.npz")
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "not a JointNet checkpoint" in r.stderr
    assert not (tmp_path / "x.npz").exists()


def test_a_labelled_sides_jointnet_without_facing_is_one_line(synth, tmp_path):
    r = _run("--checkpoint", CKPT, "--data", synth, "--out", tmp_path / "x.npz")
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "give --facing" in r.stderr
    assert not (tmp_path / "x.npz").exists()


def test_parts_in_separate_processes_assemble_to_the_same_file(synth, tmp_path):
    """--part I/K splits the shards between processes; no .npz until the assembling run, which
    then equals a single process's file."""
    one, split = tmp_path / "one.npz", tmp_path / "split.npz"
    common = ("--checkpoint", CKPT, "--facing", FACING, "--data", synth, "--split", "train", "--no-tta")
    assert _run(*common, "--out", one).returncode == 0
    for part in ("0/2", "1/2"):
        r = _run(*common, "--out", split, "--part", part)
        assert r.returncode == 0, r.stderr[-2000:]
        assert not split.exists()
    assert len(list(split.with_name(split.name + ".parts").glob("*.npy"))) == 2
    assert _run(*common, "--out", split).returncode == 0
    with np.load(one, allow_pickle=False) as a, np.load(split, allow_pickle=False) as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])
    r = _run(*common, "--out", tmp_path / "x.npz", "--part", "2/2")
    assert r.returncode == 1 and "--part" in r.stderr and r.stderr.strip().count("\n") == 0
