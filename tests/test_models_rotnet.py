"""RotNet: input normalisation, augmentation consistency, eval behaviour, overfit on tiny data."""
from __future__ import annotations

import time

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autorig.geometry.kinematics import bind_joints_from_pose, posed_joints_from_rotations
from autorig.geometry.rotations import geodesic_angle
from autorig.models.rotnet import RotNet, bind_pose_error, normalise_joints, rotnet_loss
from autorig.skeleton import PARENTS
from autorig.train.datasets import RotNetDataset, collate_dense, list_shards


def test_input_is_invariant_to_translation_and_scale(tiny_dataset):
    ds = RotNetDataset(list_shards(tiny_dataset, "train")[:1])
    j = torch.as_tensor(ds[0]["joints"])[None]
    a = normalise_joints(j)
    b = normalise_joints(j * 2.7 + torch.tensor([0.3, -1.0, 5.0]))
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def test_augmented_samples_stay_consistent(tiny_dataset):
    """After mirror + yaw, the GT rotations still turn the GT bind skeleton into the
    GT posed joints (and the bind skeleton is the mirrored bind skeleton)."""
    ds = RotNetDataset(list_shards(tiny_dataset, "train")[:1], augment=True, flip_prob=1.0, yaw=True, noise_std=0.0)
    clean = RotNetDataset(list_shards(tiny_dataset, "train")[:1], augment=False)
    for i in range(len(ds)):
        it, ref = ds[i], clean[i]
        j = it["joints"].astype(np.float64)
        R = it["rotations"].astype(np.float64)
        bind = bind_joints_from_pose(j, R, PARENTS)
        np.testing.assert_allclose(posed_joints_from_rotations(R, bind, PARENTS, j[0]), j, atol=1e-5)
        ref_bind = bind_joints_from_pose(ref["joints"].astype(np.float64), ref["rotations"].astype(np.float64), PARENTS)
        # mirrored bind skeleton = mirror of the original one, labels swapped (bone lengths kept)
        from autorig.skeleton import FLIP_PERMUTATION

        mir = (ref_bind * np.array([-1.0, 1, 1]))[list(FLIP_PERMUTATION)]
        np.testing.assert_allclose(bind - bind[0], mir - mir[0], atol=1e-4)
        assert np.allclose(np.linalg.det(R), 1.0, atol=1e-4)


def test_gt_rotations_give_zero_loss(tiny_dataset):
    ds = RotNetDataset(list_shards(tiny_dataset, "train")[:2])
    b = collate_dense([ds[i] for i in range(len(ds))])
    gt_bind = bind_joints_from_pose(b["joints"], b["rotations"], PARENTS)
    loss = rotnet_loss(b["rotations"], b["rotations"], b["joints"], gt_bind, b["height"])
    assert float(loss.total) < 1e-4


def test_eval_is_deterministic_and_batch_independent():
    torch.manual_seed(0)
    net = RotNet(hidden=64, layers=3, dropout=0.5)
    x = torch.randn(16, 22, 3)
    net.train()
    for _ in range(5):
        net(x)
    # train mode: dropout makes repeated calls differ, BatchNorm couples the batch
    assert not torch.allclose(net(x), net(x))
    net.eval()
    with torch.no_grad():
        full = net(x)
        again = net(x)
        single = net(x[3:4])
        mixed = net(torch.cat([torch.randn(5, 22, 3) * 10, x[3:4]]))[-1:]
    torch.testing.assert_close(full, again, rtol=0, atol=0)
    torch.testing.assert_close(full[3:4], single, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(single, mixed, rtol=1e-5, atol=1e-5)


def test_overfits_a_few_tiny_samples(tiny_dataset):
    """All 12 training poses of tiny, clean joints, no augmentation, dropout off.

    Metric bound: mean geodesic error < 5 degrees in eval mode (BatchNorm running
    statistics, as at inference), from ~100+ degrees at the start; the training loss
    (angle + bind-pose error) falls by >= 90%.
    """
    torch.set_num_threads(1)
    torch.manual_seed(0)
    t0 = time.time()
    ds = RotNetDataset(list_shards(tiny_dataset, "train"))
    b = collate_dense([ds[i] for i in range(len(ds))])
    gt_bind = bind_joints_from_pose(b["joints"], b["rotations"], PARENTS)
    net = RotNet(hidden=256, layers=3, dropout=0.0)
    opt = torch.optim.Adam(net.parameters(), 1e-3)

    def eval_angle() -> float:
        net.eval()
        with torch.no_grad():
            a = torch.rad2deg(geodesic_angle(net(b["joints"]), b["rotations"])).mean()
        net.train()
        return float(a)

    a0 = eval_angle()
    losses = []
    for _ in range(400):
        loss = rotnet_loss(net(b["joints"]), b["rotations"], b["joints"], gt_bind, b["height"]).total
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    a1 = eval_angle()
    net.eval()
    with torch.no_grad():
        bind = bind_pose_error(net(b["joints"]), b["joints"], gt_bind, b["height"]).mean()
    print(f"rotnet overfit: loss {losses[0]:.3f} -> {losses[-1]:.4f}, eval angle {a0:.1f} -> {a1:.2f} deg, "
          f"bind MPJPE {float(bind):.4f} h, {time.time() - t0:.1f} s")
    assert losses[-1] <= 0.1 * losses[0]
    assert a1 < 5.0 < a0


def _random_rotnet(seed: int) -> RotNet:
    torch.manual_seed(seed)
    net = RotNet(hidden=32, layers=2, dropout=0.1)
    with torch.no_grad():   # a network far from the identity bias, so its views disagree
        net.out.weight.normal_(0.0, 0.5)
    return net.eval()


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_view_averaged_rotations_are_exactly_equivariant(seed):
    """Averaged over 4 yaw quarter turns x mirror, the prediction turns with the input and
    mirrors with it, for any network; a single view (the plain forward) does not."""
    from autorig.models.rotnet import rotations_over_views, symmetry_views
    from autorig.skeleton import FLIP_PERMUTATION

    net = _random_rotnet(seed % 7)
    j = np.random.default_rng(seed).normal(0.0, 0.3, size=(22, 3))
    Y, _ = symmetry_views(4)[1]                                  # a quarter turn
    M = np.diag([-1.0, 1.0, 1.0])
    flip = np.asarray(FLIP_PERMUTATION)
    R = rotations_over_views(net, j, 4, True)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_allclose(rotations_over_views(net, j @ Y.T, 4, True), Y @ R, atol=1e-5)
    np.testing.assert_allclose(rotations_over_views(net, (j @ M)[flip], 4, True), (M @ R @ M)[flip], atol=1e-5)
    # the contrast: one view is the plain forward pass, which a random network does not make equivariant
    one = rotations_over_views(net, j, 1, False)
    with torch.inference_mode():
        plain = net(torch.as_tensor(j, dtype=torch.float32)[None])[0].double().numpy()
    np.testing.assert_allclose(one, plain, atol=1e-5)
    assert np.abs(rotations_over_views(net, j @ Y.T, 1, False) - Y @ one).max() > 1e-3


def test_symmetry_views_and_the_checkpoint_setting(tmp_path):
    from autorig.models import load_model
    from autorig.models.rotnet import symmetry_views
    from autorig.train.checkpoint import make_state, save_checkpoint

    views = symmetry_views(4, True)
    assert len(views) == 8 and [m for _, m in views] == [False] * 4 + [True] * 4
    np.testing.assert_allclose(views[0][0], np.eye(3))
    np.testing.assert_allclose(np.linalg.matrix_power(views[1][0], 4), np.eye(3), atol=1e-12)
    assert len(symmetry_views()) == 1
    net = _random_rotnet(0)
    for predict, want in (({"yaw_views": 4, "mirror": True}, {"yaw_views": 4, "mirror": True}), (None, {})):
        cfg = {"net": "rotnet", "model": dict(hidden=32, layers=2, dropout=0.1)}
        if predict:
            cfg["predict"] = predict
        save_checkpoint(tmp_path / "r.pt", make_state(net="rotnet", model=net, step=1, epoch=0, config=cfg))
        assert load_model(tmp_path / "r.pt").predict == want


def test_export_writes_the_rotnet_views_and_keeps_the_weights(tmp_path):
    """scripts/export_weights.py --rotnet-views: the pipeline then reads that many views
    (mirrored unless --no-rotnet-mirror); the weights are copied unchanged."""
    import importlib.util
    from pathlib import Path

    from autorig.models import load_model
    from autorig.models.jointnet import JointNet
    from autorig.models.skinnet import build_skinnet
    from autorig.train.checkpoint import make_state, save_checkpoint

    spec = importlib.util.spec_from_file_location(
        "export_weights", Path(__file__).resolve().parents[1] / "scripts" / "export_weights.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    net = _random_rotnet(1)
    jn = JointNet(resolution=16, channels=4, stacks=1, depth=1, blocks=1, norm="group", sigma=2.0)
    sn = build_skinnet({})
    paths = {}
    for name, m in (("rotnet", net), ("jointnet", jn), ("skinnet", sn)):
        paths[name] = tmp_path / f"{name}_in.pt"
        save_checkpoint(paths[name], make_state(net=name, model=m, step=1, epoch=0,
                                                config={"net": name, "model": dict(m.hparams)}))
    args = ["--jointnet", str(paths["jointnet"]), "--rotnet", str(paths["rotnet"]), "--skinnet", str(paths["skinnet"])]
    assert mod.main(args + ["--rotnet-views", "4", "--out", str(tmp_path / "a")]) == 0
    got = load_model(tmp_path / "a" / "rotnet.pt")
    assert got.predict == {"yaw_views": 4, "mirror": True}
    assert all(torch.equal(got.state_dict()[k], net.state_dict()[k]) for k in net.state_dict())
    assert mod.main(args + ["--rotnet-views", "1", "--no-rotnet-mirror", "--out", str(tmp_path / "b")]) == 0
    assert load_model(tmp_path / "b" / "rotnet.pt").predict == {"yaw_views": 1, "mirror": False}
    assert mod.main(args + ["--out", str(tmp_path / "c")]) == 0
    assert load_model(tmp_path / "c" / "rotnet.pt").predict == {}                 # as trained: one view
    assert mod.main(args + ["--rotnet-views", "0", "--out", str(tmp_path / "d")]) == 1
    assert not (tmp_path / "d").exists()
