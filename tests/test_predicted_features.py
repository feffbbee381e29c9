"""scripts/predicted_features.py and SkinNet's dataset on JointNet's predicted joints.

Synthetic capsule characters (tests/_synthetic_shards.py), whose shards store exact Euclidean
vertex-to-bone distances: the geodesic bone distances the script measures from the
ground-truth joints must agree with them where a bone is in sight.
"""
from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _synthetic_shards import make_dataset  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _run(*args):
    return subprocess.run([sys.executable, str(REPO / "scripts" / "predicted_features.py"), *map(str, args)],
                          cwd=REPO, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("pf"), n_train=2, n_val=1, poses=2, resolution=32)


def _predictions(root: Path, split: str, shift: float, path: Path) -> dict:
    """Ground-truth joints of every shard, the left hand moved by ``shift`` along x, as predict_joints writes."""
    from autorig.skeleton import JOINT_INDEX
    from autorig.train.datasets import list_shards, read_shard

    out = {}
    for s in list_shards(root, split):
        d = read_shard(s, ("character", "joints"))
        j = d["joints"].astype(np.float32).copy()
        j[:, JOINT_INDEX["LeftHand"], 0] += shift
        out[str(d["character"])] = j
    buf = io.BytesIO()
    np.savez(buf, **out)
    path.write_bytes(buf.getvalue())
    return out


def test_features_from_true_joints_match_the_exact_distances_and_resume(synth, tmp_path):
    from autorig.train.datasets import list_shards, predicted_feature_path, read_shard

    pred = tmp_path / "pred.npz"
    _predictions(synth, "train", 0.0, pred)
    out = tmp_path / "feat"
    r = _run("--predictions", pred, "--data", synth, "--split", "train", "--out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    for s in list_shards(synth, "train"):
        d = read_shard(s, ("character", "bone_dist", "joints", "voxel_size"))
        with np.load(predicted_feature_path(out, str(d["character"])), allow_pickle=False) as z:
            bd, j = z["bone_dist"].astype(np.float64), z["joints"]
        np.testing.assert_array_equal(j, d["joints"])
        exact = d["bone_dist"].astype(np.float64)
        assert bd.shape == exact.shape
        # each vertex's nearest bone is in sight: geodesic = Euclidean up to the voxel readout
        vs = float(d["voxel_size"].max())
        assert np.abs(bd.min(-1) - exact.min(-1)).max() < 1.5 * vs
        assert (bd >= exact - 1.5 * vs).all()          # a path through the volume is never shorter
    # resume: a finished character is skipped, a deleted one rebuilt
    files = sorted(out.glob("*.npz"))
    kept = files[0].stat().st_mtime_ns
    files[1].unlink()
    r = _run("--predictions", pred, "--data", synth, "--split", "train", "--out", out)
    assert r.returncode == 0 and "1 characters written" in r.stdout
    assert files[0].stat().st_mtime_ns == kept and files[1].exists()


def test_skinnet_dataset_uses_the_predicted_joints_and_their_distances(synth, tmp_path):
    from autorig.models.skinnet import vertex_features
    from autorig.train.datasets import SkinNetDataset, list_shards

    pred = tmp_path / "pred.npz"
    joints = _predictions(synth, "train", 0.05, pred)
    out = tmp_path / "feat"
    assert _run("--predictions", pred, "--data", synth, "--split", "train", "--out", out).returncode == 0
    shards = list_shards(synth, "train")
    gt = SkinNetDataset(shards)
    on = SkinNetDataset(shards, predicted_features=out, prediction_prob=1.0)
    off = SkinNetDataset(shards, predicted_features=out, prediction_prob=0.0)
    np.testing.assert_array_equal(off[0]["x"], gt[0]["x"])
    char = gt.characters[0]
    with np.load(out / f"{char}.npz", allow_pickle=False) as z:
        want = vertex_features(gt.verts[0][0].astype(np.float64), z["bone_dist"][0].astype(np.float32),
                               joints[char][0].astype(np.float64), gt.tau)
    np.testing.assert_allclose(on[0]["x"], want, rtol=1e-6, atol=1e-6)
    assert np.abs(on[0]["x"] - gt[0]["x"]).max() > 0.01                 # the moved hand shows
    np.testing.assert_array_equal(on[0]["v_weights"], gt[0]["v_weights"])  # targets stay the truth
    # only on the shards they were made on: another draw of the same characters keeps its own features
    assert len(shards) > 1
    part = SkinNetDataset(shards, predicted_features=out, prediction_prob=1.0, predicted_shards=shards[1:])
    assert part.pred_bd[0] is None and all(b is not None for b in part.pred_bd[1:])
    np.testing.assert_array_equal(part[0]["x"], gt[0]["x"])
    # a shard without features falls back to the stored ones; a missing folder is one clear error
    (out / f"{char}.npz").unlink()
    np.testing.assert_array_equal(SkinNetDataset(shards, predicted_features=out, prediction_prob=1.0)[0]["x"],
                                  gt[0]["x"])
    from autorig.errors import InputError

    with pytest.raises(InputError, match="not found"):
        SkinNetDataset(shards, predicted_features=tmp_path / "nope")


def test_missing_predictions_are_one_line(synth, tmp_path):
    pred = tmp_path / "pred.npz"
    np.savez(pred, other=np.zeros((2, 22, 3), np.float32))
    r = _run("--predictions", pred, "--data", synth, "--split", "train", "--out", tmp_path / "f")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "no predictions" in r.stderr
    assert not list((tmp_path / "f").glob("*.npz"))
    r = _run("--predictions", tmp_path / "absent.npz", "--data", synth, "--out", tmp_path / "f")
    assert r.returncode == 1 and r.stderr.startswith("predicted_features: error:") and "Traceback" not in r.stderr


def test_a_folder_of_other_predictions_is_refused_not_mixed(synth, tmp_path):
    import json

    out = tmp_path / "feat"
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    _predictions(synth, "train", 0.0, a)
    _predictions(synth, "train", 0.05, b)
    assert _run("--predictions", a, "--data", synth, "--split", "train", "--out", out).returncode == 0
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["split"] == "train" and prov["data_manifest_hash"].startswith("synthetic")
    before = {p.name: p.read_bytes() for p in out.glob("*.npz")}
    r = _run("--predictions", b, "--data", synth, "--split", "train", "--out", out)
    assert r.returncode == 1 and "other predictions" in r.stderr and "Traceback" not in r.stderr
    assert {p.name: p.read_bytes() for p in out.glob("*.npz")} == before
    assert _run("--predictions", a, "--data", synth, "--split", "train", "--out", out).returncode == 0  # same: resumes


def test_train_skinnet_on_predicted_features_validates_on_them(synth, tmp_path):
    """augment.predicted_features / val_predicted_features: the trainer runs on them, reports
    the validation on the predicted joints (valpf_*) beside the usual one, and its checkpoint's
    config carries each folder's provenance.json."""
    import csv
    import os

    feats = {}
    for split, shift in (("train", 0.05), ("val", 0.08)):
        pred = tmp_path / f"pred_{split}.npz"
        _predictions(synth, split, shift, pred)
        feats[split] = tmp_path / f"feat_{split}"
        assert _run("--predictions", pred, "--data", synth, "--split", split, "--out", feats[split]).returncode == 0
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "train_skinnet.py"), "--config",
                        str(REPO / "configs" / "skinnet.yaml"), f"data.root={synth}", f"out_dir={out}", "threads=1",
                        "train.tensorboard=false", "train.epochs=1", "model.channels=8", "model.layers=1",
                        "model.global_channels=8", "model.head=[16]", "train.batch_size=2",
                        f"augment.predicted_features={feats['train']}", "augment.prediction_prob=1.0",
                        f"augment.val_predicted_features={feats['val']}"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    with open(out / "metrics.csv", newline="") as f:
        row = list(csv.DictReader(f))[-1]
    assert float(row["valpf_loss"]) != float(row["val_loss"])
    from autorig.train.checkpoint import load_checkpoint

    aug = load_checkpoint(out / "last.pt")["config"]["augment"]
    for key, split in (("predicted_features", "train"), ("val_predicted_features", "val")):
        assert aug[f"{key}_provenance"] == json.loads((feats[split] / "provenance.json").read_text())


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_shard_parts_cover_the_shards_once(k):
    from autorig.train.datasets import shard_part

    shards = [Path(f"s{i}.npz") for i in range(7)]
    parts = [shard_part(shards, f"{i}/{k}") for i in range(k)]
    assert sorted(p for part in parts for p in part) == sorted(shards)
    assert shard_part(shards, None) == shards
    for bad in ("2/2", "-1/2", "x", "1/2/3"):
        with pytest.raises(ValueError, match="expected I/K"):
            shard_part(shards, bad)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 2), max_size=40), st.integers(1, 12))
def test_spread_per_kind_takes_each_kind_alike_from_first_to_last(kinds, n):
    """Up to n distinct items of every kind, all of that kind, its first and last among them
    when n >= 2, and none of a kind that has no items."""
    from autorig.train.datasets import spread_per_kind

    got = spread_per_kind(kinds, n)
    assert len(got) == len(set(got))
    for code in set(kinds):
        items = [i for i, k in enumerate(kinds) if k == code]
        mine = [i for i in got if kinds[i] == code]
        assert len(mine) == min(n, len(items)) and set(mine) <= set(items)
        if n >= 2:
            assert items[0] in mine and items[-1] in mine
    assert all(0 <= i < len(kinds) for i in got)
