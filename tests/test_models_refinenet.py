"""RefineNet (autorig/models/refinenet.py): its geometry as properties, its trainer end to end.

- the patch reader agrees with the grid's own trilinear sampler;
- the skeleton frame is a rotation that turns with the skeleton, its x axis from right to left;
- the whole network is equivariant to quarter turns of the input about the vertical (grid, joints
  and output turn together), with random weights: the patches follow the frame exactly;
- a fresh network is the identity, and training on collapsed clavicles and hips moves them apart.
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

from autorig.geometry.voxel import GridSpec, SDFGrid
from autorig.models.refinenet import RefineNet, refine_joints, sample_grid, skeleton_frame
from autorig.skeleton import FLIP_PERMUTATION, JOINT_INDEX, SYMMETRIC_PAIRS

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _synthetic_shards import make_dataset  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
YAW90 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])   # x' = z, z' = -x


def _turn_grid(values: np.ndarray) -> np.ndarray:
    """(R, R, R) grid centred on the origin -> the same grid turned by YAW90 (voxel [k, j, R-1-i] <- [i, j, k])."""
    return np.ascontiguousarray(values.transpose(2, 1, 0)[:, :, ::-1])


def _skeleton(rng) -> np.ndarray:
    """A loose T-pose with noise, left joints at +x, in a unit box around the origin."""
    from _synthetic_shards import rest_skeleton

    j = rest_skeleton()
    j = (j - j.mean(0)) / (j.max(0) - j.min(0)).max() * 0.8
    return j + rng.normal(0.0, 0.01, j.shape)


@pytest.mark.parametrize("seed", range(4))
def test_sample_grid_matches_the_grids_trilinear_sampler(seed):
    rng = np.random.default_rng(seed)
    R = int(rng.integers(5, 20))
    spec = GridSpec(origin=rng.normal(size=3), voxel_size=float(rng.uniform(0.01, 0.2)), resolution=R)
    grid = SDFGrid(values=rng.normal(size=(R, R, R)), spec=spec)
    # inside the grid and beyond it (border values both ways)
    pts = spec.origin + rng.uniform(-0.2, 1.2, size=(200, 3)) * R * spec.voxel_size
    got = sample_grid(torch.tensor(grid.values)[None], torch.tensor(spec.origin)[None],
                      torch.tensor([spec.voxel_size], dtype=torch.float64), torch.tensor(pts)[None])[0].numpy()
    np.testing.assert_allclose(got, grid.sample(pts), atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_skeleton_frame_is_a_rotation_that_turns_with_the_skeleton(seed):
    rng = np.random.default_rng(seed)
    j = _skeleton(rng)
    F = skeleton_frame(torch.tensor(j)[None])[0].numpy()
    np.testing.assert_allclose(F @ F.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(F) == pytest.approx(1.0)
    np.testing.assert_allclose(F[1], [0.0, 1.0, 0.0])
    assert F[0, 0] > 0.9  # left joints at +x: the across axis points from right to left
    theta = rng.uniform(0, 2 * np.pi)
    Y = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    F2 = skeleton_frame(torch.tensor(j @ Y.T)[None])[0].numpy()
    np.testing.assert_allclose(F2, F @ Y.T, atol=1e-10)
    # the mirror with its side labels swapped: the across axis mirrors and flips, the frame stays proper
    M = np.diag([-1.0, 1.0, 1.0])
    F3 = skeleton_frame(torch.tensor((j @ M)[list(FLIP_PERMUTATION)])[None])[0].numpy()
    np.testing.assert_allclose(F3[0], -(M @ F[0]), atol=1e-10)
    assert np.linalg.det(F3) == pytest.approx(1.0)


def test_skeleton_frame_falls_back_to_x_when_every_pair_collapses():
    j = np.zeros((1, 22, 3))
    np.testing.assert_allclose(skeleton_frame(torch.tensor(j))[0].numpy(), np.eye(3), atol=0)


def _random_net(seed: int) -> RefineNet:
    torch.manual_seed(seed)
    net = RefineNet(patch=6, spacings=(1.0, 2.0), width=4, hidden=16, max_offset=0.1, resolution=16).double()
    with torch.no_grad():
        for p in net.head[-1].parameters():   # the zero-initialised output layer: give it weights
            p.normal_(0.0, 0.5)
    return net.eval()


@pytest.mark.parametrize("seed", range(3))
def test_refinenet_is_equivariant_to_quarter_turns(seed):
    rng = np.random.default_rng(seed)
    R = 16
    vs = 1.0 / R
    origin = np.full(3, -R * vs / 2)                    # centred on 0: a quarter turn maps voxels to voxels
    values = rng.uniform(-1.0, 1.0, size=(R, R, R))
    joints = _skeleton(rng) * 0.7
    net = _random_net(seed)
    t = lambda a: torch.tensor(a)[None]  # noqa: E731
    out = net(t(values), t(origin), torch.tensor([vs], dtype=torch.float64), t(joints))[0].detach().numpy()
    out2 = net(t(_turn_grid(values)), t(origin), torch.tensor([vs], dtype=torch.float64),
               t(joints @ YAW90.T))[0].detach().numpy()
    assert np.abs(out - joints).max() > 1e-3            # the random head moves the joints
    np.testing.assert_allclose(out2, out @ YAW90.T, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_refine_joints_is_equivariant_to_the_mirror(seed):
    rng = np.random.default_rng(seed)
    R = 16
    vs = 1.0 / R
    origin = rng.normal(0.0, 0.1, size=3) - R * vs / 2     # any corner: the mirror moves it
    sdf = rng.uniform(-0.5, 0.5, size=(R, R, R))
    joints = _skeleton(rng) * 0.7 + origin + R * vs / 2
    net = _random_net(seed)
    out = refine_joints(net, sdf[None], origin[None], np.array([vs]), joints[None])[0]
    om = origin.copy()
    om[0] = -origin[0] - R * vs
    M = np.diag([-1.0, 1.0, 1.0])
    flip = list(FLIP_PERMUTATION)
    out_m = refine_joints(net, np.ascontiguousarray(sdf[::-1])[None], om[None], np.array([vs]),
                          (joints @ M)[flip][None])[0]
    assert np.abs(out - joints).max() > 1e-3
    np.testing.assert_allclose(out_m, (out @ M)[flip], atol=1e-9)
    # without the mirrored pass the network alone is not mirror-equivariant
    one = refine_joints(net, sdf[None], origin[None], np.array([vs]), joints[None], mirror=False)[0]
    one_m = refine_joints(net, np.ascontiguousarray(sdf[::-1])[None], om[None], np.array([vs]),
                          (joints @ M)[flip][None], mirror=False)[0]
    assert np.abs(one_m - (one @ M)[flip]).max() > 1e-4


def test_a_fresh_refinenet_returns_the_decoded_joints():
    rng = np.random.default_rng(0)
    net = RefineNet(patch=6, width=4, hidden=16, resolution=16).eval()
    sdf = rng.normal(size=(2, 16, 16, 16)).astype(np.float32) * 0.05
    j = rng.normal(size=(2, 22, 3)) * 0.3
    out = refine_joints(net, sdf, np.full((2, 3), -0.5), np.full(2, 1 / 16), j)
    np.testing.assert_allclose(out, j, atol=1e-6)


def _collapsed_predictions(root: Path, path: Path) -> None:
    """JointNet-like predictions that put every clavicle and hip pair on its midpoint."""
    out = {}
    rng = np.random.default_rng(0)
    for f in sorted(root.glob("*/*.npz")):
        with np.load(f) as z:
            j = z["joints"].astype(np.float64).copy()
            name = str(z["character"])
        for n in ("Shoulder", "UpLeg"):
            a, b = JOINT_INDEX["Left" + n], JOINT_INDEX["Right" + n]
            mid = (j[:, a] + j[:, b]) / 2
            j[:, a], j[:, b] = mid, mid
        out[name] = (j + rng.normal(0.0, 0.002, j.shape)).astype(np.float32)
    np.savez(path, **out)


def _train(root: Path, pred: Path, out: Path, extra: list[str], resume: bool = False):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    cmd = [sys.executable, str(REPO / "scripts" / "train_refinenet.py"),
           "--config", str(REPO / "configs" / "refinenet.yaml")]
    cmd += (["--resume"] if resume else []) + [
        f"data.root={root}", f"data.val_root={root}", f"out_dir={out}", f"data.val_predictions={pred}",
        f"augment.predictions={pred}",
        "threads=1", "seed=3", "train.tensorboard=false", "model.patch=8", "model.width=4", "model.hidden=32",
        "model.resolution=32", "train.batch_size=4", "train.warmup_steps=0", "train.best_metric=val_mpjpe", *extra]
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def collapsed_root(tmp_path_factory):
    root = make_dataset(tmp_path_factory.mktemp("refine"), n_train=3, n_val=1, poses=4, resolution=32)
    _collapsed_predictions(root, root / "pred.npz")
    return root


def _metrics(out: Path) -> list[dict]:
    with open(out / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_training_pulls_collapsed_pairs_apart(collapsed_root, tmp_path):
    # the mirror doubles the 12 poses; always the predictions (no GT-with-noise inputs)
    _train(collapsed_root, collapsed_root / "pred.npz", tmp_path, ["train.epochs=40", "train.lr=3e-3",
                                                                    "augment.prediction_prob=1.0"])
    rows = _metrics(tmp_path)
    first, last = rows[0], rows[-1]
    assert float(first["val_collapsed_in"]) > 0.45   # two of the four scored pairs, in every pose
    assert float(last["val_mpjpe"]) < 0.8 * float(last["val_mpjpe_in"])
    assert float(last["val_collapsed"]) < float(last["val_collapsed_in"])
    from autorig.models import load_model

    net = load_model(tmp_path / "best.pt", "refinenet")
    assert not net.training
    with np.load(sorted((collapsed_root / "val").glob("*.npz"))[0]) as z, np.load(collapsed_root / "pred.npz") as p:
        pred = p[str(z["character"])][:1].astype(np.float64)
        out = refine_joints(net, z["sdf"][:1].astype(np.float32), z["grid_origin"][:1], z["voxel_size"][:1], pred)
        gt = z["joints"][:1]
    a, b = SYMMETRIC_PAIRS[0]   # the clavicles
    assert np.linalg.norm(out[0, a] - out[0, b]) > np.linalg.norm(pred[0, a] - pred[0, b])
    assert np.abs(out - gt).mean() < np.abs(pred - gt).mean()

    # exported beside the other networks, without the optimiser, and loaded by the pipeline's Models
    from _rig_helpers import tiny_weights

    from autorig.models.loader import Models

    src, folder = tiny_weights(), tmp_path / "weights"
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "export_weights.py"),
                        "--jointnet", str(src / "jointnet.pt"), "--rotnet", str(src / "rotnet.pt"),
                        "--skinnet", str(src / "skinnet.pt"),
                        "--refinenet", str(tmp_path / "best.pt"), "--out", str(folder)],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (folder / "refinenet.pt").stat().st_size < (tmp_path / "best.pt").stat().st_size
    models = Models.load(folder)
    assert models.refinenet is not None and not models.refinenet.training


@pytest.mark.slow
def test_resume_continues_exactly(collapsed_root, tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    _train(collapsed_root, collapsed_root / "pred.npz", full, ["train.epochs=2"])
    _train(collapsed_root, collapsed_root / "pred.npz", cut, ["train.epochs=2", "train.max_steps=4"])
    _train(collapsed_root, collapsed_root / "pred.npz", cut, ["train.epochs=2"], resume=True)
    with open(full / "steps.csv") as f, open(cut / "steps.csv") as g:
        a = {r["step"]: float(r["loss"]) for r in csv.DictReader(f)}
        b = {r["step"]: float(r["loss"]) for r in csv.DictReader(g)}
    assert a.keys() == b.keys() and len(a) >= 6
    for k in a:
        assert b[k] == pytest.approx(a[k], rel=1e-6, abs=1e-9), k


def test_validation_without_predictions_is_one_clear_error(collapsed_root, tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "train_refinenet.py"), "--config",
                        str(REPO / "configs" / "refinenet.yaml"), f"data.root={collapsed_root}",
                        f"data.val_root={collapsed_root}", f"out_dir={tmp_path}"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == ["error: data.val_predictions is required (scripts/predict_joints.py "
                                             "on the validation split)"]


def test_two_draws_of_the_same_characters_each_take_their_own_predictions(collapsed_root, tmp_path):
    """Predictions paired with the folders they were made on: a second draw holds the same
    character names with other poses, so one file per folder (``augment.predicted_roots`` as long as
    ``augment.predictions``); merged, the names clash and the dataset refuses them."""
    import shutil

    from autorig.train.datasets import RefineNetDataset, list_shards

    second = tmp_path / "draw2"
    shutil.copytree(collapsed_root / "train", second / "train")
    files = []
    for k, root in enumerate((collapsed_root, second)):
        out = {}
        for f in list_shards(root, "train"):
            with np.load(f) as z:
                out[str(z["character"])] = np.full(z["joints"].shape, float(k + 1), dtype=np.float32)
        files.append(tmp_path / f"pred{k}.npz")
        np.savez(files[-1], **out)
    shards = [list_shards(collapsed_root, "train"), list_shards(second, "train")]
    ds = RefineNetDataset(shards[0] + shards[1], predictions=files, predicted_shards=shards)
    assert len(ds.pred) == 6
    for path, pred in zip(shards[0] + shards[1], ds.pred):
        expected = 1.0 if path in shards[0] else 2.0
        assert pred is not None and np.all(pred == expected), path
    with pytest.raises(ValueError, match="already predicted in another file"):
        RefineNetDataset(shards[0] + shards[1], predictions=files, predicted_shards=shards[0] + shards[1])
