"""FrontNet (autorig/models/frontnet.py): its symmetries as properties, its trainer end to end.

- the logit is invariant to quarter turns of the input about the vertical (grid and joints turn
  together), with random weights: the patches follow the skeleton's frame exactly;
- ``front_logit`` is exactly invariant to the mirror (x -> -x with the side labels swapped), which one
  pass of the network is not;
- swapping the side labels turns the skeleton's frame by half a turn, and twice gives it back;
- trained on capsule-men whose toes point forward, it tells a skeleton's front from the same skeleton
  with its labels swapped on validation characters it never saw, and the export loads in the pipeline.
"""
from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from autorig.models.frontnet import FrontNet, front_logit, swap_sides
from autorig.models.refinenet import skeleton_frame
from autorig.skeleton import FLIP_PERMUTATION

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _synthetic_shards import make_dataset  # noqa: E402
from test_models_refinenet import YAW90, _skeleton, _turn_grid  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _random_net(seed: int) -> FrontNet:
    torch.manual_seed(seed)
    return FrontNet(patch=6, spacings=(1.0, 2.0), width=4, hidden=8, resolution=16).double().eval()


@pytest.mark.parametrize("seed", range(3))
def test_frontnet_is_invariant_to_quarter_turns(seed):
    rng = np.random.default_rng(seed)
    R = 16
    vs = 1.0 / R
    origin = np.full(3, -R * vs / 2)                    # centred on 0: a quarter turn maps voxels to voxels
    values = rng.uniform(-1.0, 1.0, size=(R, R, R))
    joints = _skeleton(rng) * 0.7
    net = _random_net(seed)
    t = lambda a: torch.tensor(a)[None]  # noqa: E731
    vsz = torch.tensor([vs], dtype=torch.float64)
    with torch.no_grad():
        out = net(t(values), t(origin), vsz, t(joints)).item()
        turned = [net(t(v), t(origin), vsz, t(j)).item() for v, j in
                  ((_turn_grid(values), joints @ YAW90.T), (_turn_grid(_turn_grid(values)), joints @ YAW90.T @ YAW90.T))]
        other = net(t(values), t(origin), vsz, t(joints + rng.normal(0, 0.05, joints.shape))).item()
    assert turned == pytest.approx([out, out], abs=1e-9)
    assert abs(other - out) > 1e-6                      # it does read the joints


@pytest.mark.parametrize("seed", range(3))
def test_front_logit_is_invariant_to_the_mirror(seed):
    rng = np.random.default_rng(seed)
    R = 16
    vs = 1.0 / R
    origin = rng.normal(0.0, 0.1, size=3) - R * vs / 2     # any corner: the mirror moves it
    sdf = rng.uniform(-0.5, 0.5, size=(R, R, R))
    joints = _skeleton(rng) * 0.7 + origin + R * vs / 2
    net = _random_net(seed)
    om = origin.copy()
    om[0] = -origin[0] - R * vs
    M = np.diag([-1.0, 1.0, 1.0])
    mirrored = (np.ascontiguousarray(sdf[::-1])[None], om[None], np.array([vs]), (joints @ M)[list(FLIP_PERMUTATION)][None])
    plain = (sdf[None], origin[None], np.array([vs]), joints[None])
    assert front_logit(net, *mirrored)[0] == pytest.approx(front_logit(net, *plain)[0], abs=1e-9)
    # one pass alone is not mirror-invariant
    assert abs(front_logit(net, *mirrored, mirror=False)[0] - front_logit(net, *plain, mirror=False)[0]) > 1e-6


@pytest.mark.parametrize("seed", range(4))
def test_swapping_the_labels_turns_the_frame_half_a_turn(seed):
    j = torch.tensor(_skeleton(np.random.default_rng(seed)))[None]
    F, Fs = skeleton_frame(j)[0], skeleton_frame(swap_sides(j))[0]
    np.testing.assert_allclose(Fs.numpy(), (torch.diag(torch.tensor([-1.0, 1.0, -1.0], dtype=j.dtype)) @ F).numpy(),
                               atol=1e-12)
    assert torch.equal(swap_sides(swap_sides(j)), j)


def _half_swapped_predictions(root: Path, path: Path) -> None:
    """JointNet-like predictions (the true joints with a little noise) whose side labels are swapped in
    every other pose: half of them read from behind."""
    out = {}
    rng = np.random.default_rng(0)
    flip = list(FLIP_PERMUTATION)
    for f in sorted(root.glob("*/*.npz")):
        with np.load(f) as z:
            j = z["joints"].astype(np.float64).copy()
            name = str(z["character"])
        j[1::2] = j[1::2][:, flip]
        out[name] = (j + rng.normal(0.0, 0.003, j.shape)).astype(np.float32)
    np.savez(path, **out)


def _train(root: Path, pred: Path, out: Path, extra: list[str], resume: bool = False):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    cmd = [sys.executable, str(REPO / "scripts" / "train_frontnet.py"), "--config", str(REPO / "configs" / "frontnet.yaml")]
    cmd += (["--resume"] if resume else []) + [
        f"data.root={root}", f"data.val_root={root}", f"out_dir={out}", f"data.val_predictions={pred}",
        f"augment.predictions={pred}", "threads=1", "seed=3", "train.tensorboard=false", "model.patch=8",
        "model.width=4", "model.hidden=16", "model.resolution=32", "train.batch_size=4", "train.warmup_steps=0",
        "train.best_metric=val_wrong_side", *extra]
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def swapped_root(tmp_path_factory):
    root = make_dataset(tmp_path_factory.mktemp("front"), n_train=4, n_val=2, poses=4, resolution=32)
    _half_swapped_predictions(root, root / "pred.npz")
    return root


def _metrics(out: Path) -> list[dict]:
    with open(out / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_training_tells_the_front_from_the_back(swapped_root, tmp_path):
    _train(swapped_root, swapped_root / "pred.npz", tmp_path, ["train.epochs=25", "train.lr=3e-3"])
    rows = _metrics(tmp_path)
    assert float(rows[0]["val_wrong_side_in"]) == pytest.approx(0.5)   # every other validation pose swapped
    assert float(rows[-1]["val_wrong_side"]) <= 0.125                  # at most 1 of the 8 kept the wrong way
    assert float(rows[-1]["val_bce"]) < float(rows[0]["val_bce"])
    from autorig.models import load_model

    net = load_model(tmp_path / "best.pt", "frontnet")
    assert not net.training
    with np.load(sorted((swapped_root / "val").glob("*.npz"))[0]) as z:
        gt = z["joints"].astype(np.float64)
        args = (z["sdf"].astype(np.float32), z["grid_origin"], z["voxel_size"])
    front = front_logit(net, *args, gt)
    back = front_logit(net, *args, gt[:, list(FLIP_PERMUTATION)])
    assert (front > back).mean() >= 0.75, (front, back)

    # exported beside the other networks, without the optimiser, and loaded by the pipeline's Models
    from _rig_helpers import tiny_weights

    from autorig.models.loader import Models

    src, folder = tiny_weights(), tmp_path / "weights"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "export_weights.py"),
                        "--jointnet", str(src / "jointnet.pt"), "--rotnet", str(src / "rotnet.pt"),
                        "--skinnet", str(src / "skinnet.pt"), "--frontnet", str(tmp_path / "best.pt"),
                        "--out", str(folder)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (folder / "frontnet.pt").stat().st_size < (tmp_path / "best.pt").stat().st_size
    models = Models.load(folder)
    assert models.frontnet is not None and not models.frontnet.training


@pytest.mark.slow
def test_resume_continues_exactly(swapped_root, tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    _train(swapped_root, swapped_root / "pred.npz", full, ["train.epochs=2"])
    _train(swapped_root, swapped_root / "pred.npz", cut, ["train.epochs=2", "train.max_steps=5"])
    _train(swapped_root, swapped_root / "pred.npz", cut, ["train.epochs=2"], resume=True)
    with open(full / "steps.csv") as f, open(cut / "steps.csv") as g:
        a = {r["step"]: float(r["loss"]) for r in csv.DictReader(f)}
        b = {r["step"]: float(r["loss"]) for r in csv.DictReader(g)}
    assert a.keys() == b.keys() and len(a) >= 8
    for k in a:
        assert b[k] == pytest.approx(a[k], rel=1e-6, abs=1e-9), k


def test_validation_without_predictions_is_one_clear_error(swapped_root, tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "train_frontnet.py"), "--config",
                        str(REPO / "configs" / "frontnet.yaml"), f"data.root={swapped_root}",
                        f"data.val_root={swapped_root}", f"out_dir={tmp_path}"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == ["error: data.val_predictions is required (scripts/predict_joints.py "
                                             "on the validation split)"]
