"""The real-character source of the dataset builder and the anny/real separation downstream.

Planning (share, split list, missing roots) runs on empty placeholder files, since it only
lists files; the build, trainer, decoder-tuning and evaluation tests use synthetic
characters and shards (tests/_synthetic_shards.py). Tests on ../shared skip without it.
"""
from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _synthetic_shards import make_character, write_shard  # noqa: E402

from autorig.skeleton import FLIP_PERMUTATION, JOINT_INDEX, NUM_JOINTS, PARENTS  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TOES = [JOINT_INDEX["LeftToeBase"], JOINT_INDEX["RightToeBase"]]


def _files(root: Path, names: list[str]) -> Path:
    for n in names:
        p = root / n
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"")
    return root


def _cfg(tmp_path: Path, sources: list[dict], per_character: int = 10, **chars) -> dict:
    from autorig.data.build import load_config

    path = tmp_path / "cfg.yaml"
    import yaml

    path.write_text(yaml.safe_dump({"seed": 3, "characters": {"sources": sources, "stylised_fraction": 0.0, **chars},
                                    "poses": {"per_character": per_character, "bvh_roots": []}}))
    return load_config(path)


# ------------------------------------------------------------------------------------ planning


@pytest.mark.parametrize("share,copies", [(0.4, 1), (0.25, 2), (0.6, 1)])
def test_share_sets_poses_per_real_character(tmp_path, share, copies):
    from autorig.data.build import plan_sources

    a = _files(tmp_path / "a", [f"pack1/c{i}.glb" for i in range(5)])
    b = _files(tmp_path / "b", ["x.fbx", "y.fbx"])
    cfg = _cfg(tmp_path, [{"kind": "anny", "count": 40},
                          {"kind": "rigged", "roots": [str(a), str(b)], "share": share, "copies": copies}])
    tasks, info = plan_sources(cfg)
    n_real = 7 * copies
    expect = max(1, round(share / (1 - share) * 40 * 10 / n_real))
    real = [t for t in tasks if t.source_kind == "real"]
    assert len(real) == n_real and {t.poses for t in real} == {expect}
    assert info[1]["poses_per_character"] == expect and info[1]["planned_samples"] == n_real * expect
    anny = sum(10 for t in tasks if t.source_kind == "anny")
    got = n_real * expect / (n_real * expect + anny)
    # rounding the per-character count moves the share by at most half a pose per character
    assert abs(got - share) <= 0.5 * n_real / (n_real * expect + anny) + 1e-9
    assert all(t.poses is None for t in tasks if t.kind == "anny")  # poses.per_character


def test_explicit_poses_and_duplicate_ids(tmp_path):
    from autorig.data.build import plan_sources

    a = _files(tmp_path / "a", ["p/c.glb"])
    cfg = _cfg(tmp_path, [{"kind": "anny", "count": 3}, {"kind": "rigged", "root": str(a), "poses": 7}])
    assert [t.poses for t in plan_sources(cfg)[0] if t.kind == "rigged"] == [7]
    cfg = _cfg(tmp_path, [{"kind": "rigged", "root": str(a)}, {"kind": "rigged", "root": str(a)}])
    with pytest.raises(ValueError, match="same id"):
        plan_sources(cfg)
    with pytest.raises(ValueError, match="share"):  # a share of nothing
        plan_sources(_cfg(tmp_path, [{"kind": "anny", "count": 0}, {"kind": "rigged", "root": str(a), "share": 0.4}]))
    with pytest.raises(ValueError, match="share"):
        plan_sources(_cfg(tmp_path, [{"kind": "anny", "count": 2}, {"kind": "rigged", "root": str(a), "share": 1.0}]))


def test_same_file_name_in_two_packs_gets_two_ids(tmp_path):
    from autorig.data.build import plan_characters

    a = _files(tmp_path / "a", ["kit_1.0/Knight.glb", "kit_2.0/Knight.glb"])
    ids = sorted(t.id for t in plan_characters(_cfg(tmp_path, [{"kind": "rigged", "root": str(a)}])))
    assert ids == ["rig_kit_1_0__Knight", "rig_kit_2_0__Knight"]


def test_missing_root_fails_unless_optional(tmp_path):
    from autorig.data.build import plan_sources

    a = _files(tmp_path / "a", ["c.glb"])
    gone = tmp_path / "not_there"
    with pytest.raises(FileNotFoundError, match="not_there"):
        plan_sources(_cfg(tmp_path, [{"kind": "rigged", "roots": [str(a), str(gone)]}]))
    tasks, info = plan_sources(_cfg(tmp_path, [{"kind": "anny", "count": 2},
                                               {"kind": "rigged", "roots": [str(a), str(gone)], "optional": True,
                                                "share": 0.5}]))
    assert [t.id for t in tasks if t.kind == "rigged"] == ["rig_c"]
    assert info[1]["missing_roots"] == [str(gone)] and info[1]["files"] == 1
    # nothing found at all: no real characters, the anny bodies are unchanged
    tasks, info = plan_sources(_cfg(tmp_path, [{"kind": "anny", "count": 2},
                                               {"kind": "rigged", "roots": [str(gone)], "optional": True,
                                                "share": 0.5}]))
    assert [t.kind for t in tasks] == ["anny", "anny"] and info[1]["planned_samples"] == 0


def test_split_list_is_honoured_and_variants_share_a_split(tmp_path):
    from autorig.data.build import plan_sources

    names = ["kit_1.0/Knight.glb", "kit_2.0/Knight.glb", "kit_1.0/Mage.glb", "kit_2.0/Mage.glb",
             "solo/Robot.fbx"] + [f"extra/u{i}.glb" for i in range(12)]
    a = _files(tmp_path / "a", names)
    (tmp_path / "split.yaml").write_text(
        "designs:\n"
        "  knight: {split: test, files: [kit_1.0/Knight.glb, kit_2.0/Knight.glb]}\n"
        "  mage: {split: val, files: [kit_1.0/Mage.glb, kit_2.0/Mage.glb]}\n"
        "  robot: {split: train, files: [solo/Robot.fbx]}\n")
    cfg = _cfg(tmp_path, [{"kind": "anny", "count": 20},
                          {"kind": "rigged", "root": str(a), "split_list": "split.yaml", "copies": 2}],
               split_fractions={"train": 0.5, "val": 0.25, "test": 0.25})
    tasks, info = plan_sources(cfg)
    by_rel: dict[str, set] = {}
    for t in tasks:
        if t.rel_path:
            by_rel.setdefault(t.rel_path, set()).add(t.split)
    assert all(len(s) == 1 for s in by_rel.values())  # copies keep their file's split
    assert by_rel["kit_1.0/Knight.glb"] == by_rel["kit_2.0/Knight.glb"] == {"test"}
    assert by_rel["kit_1.0/Mage.glb"] == by_rel["kit_2.0/Mage.glb"] == {"val"}
    assert by_rel["solo/Robot.fbx"] == {"train"}
    assert {t.design for t in tasks if t.rel_path == "kit_2.0/Knight.glb"} == {"knight"}
    assert sorted(info[1]["unlisted"]) == sorted(f"extra/u{i}.glb" for i in range(12))
    # the unlisted files are hash-split by the fractions (deterministically, not all in one split)
    unl = Counter(next(iter(by_rel[f"extra/u{i}.glb"])) for i in range(12))
    assert len(unl) >= 2
    assert [t.split for t in plan_sources(cfg)[0]] == [t.split for t in tasks]


def test_split_list_refuses_a_file_in_two_splits(tmp_path):
    from autorig.data.build import read_split_list

    p = tmp_path / "s.yaml"
    p.write_text("designs:\n  a: {split: train, files: [x.glb]}\n  b: {split: test, files: [x.glb]}\n")
    with pytest.raises(ValueError, match="two designs"):
        read_split_list(p)
    p.write_text("designs:\n  a: {split: holdout, files: [x.glb]}\n")
    with pytest.raises(ValueError, match="holdout"):
        read_split_list(p)


def test_shipped_split_list_spreads_packs_and_keeps_designs_together():
    from autorig.data.build import read_split_list

    listed = read_split_list(REPO / "configs" / "data" / "real_characters.yaml")
    splits = Counter(s for s, _ in listed.values())
    n = len(listed)
    assert 0.65 <= splits["train"] / n <= 0.75 and 0.1 <= splits["val"] / n <= 0.2 and 0.1 <= splits["test"] / n <= 0.2
    packs: dict[str, dict[str, set]] = {}
    for f, (s, design) in listed.items():
        packs.setdefault(f.split("/")[0].replace("_glb", "").replace("_2.0", ""), {}).setdefault(design, set()).add(s)
    for pack, designs in packs.items():
        assert all(len(s) == 1 for s in designs.values())
        if len(designs) >= 3:
            assert any(s != {"train"} for s in designs.values()), pack
        if len(designs) == 1:
            assert next(iter(designs.values())) == {"train"}, pack
    # KayKit 2.0 remodels share the 1.0 design's split
    for f, (s, _) in listed.items():
        if f.startswith("kaykit_adventurers/"):
            assert listed[f.replace("kaykit_adventurers/", "kaykit_adventurers_2.0/")][0] == s


def test_shipped_config_plan_on_shared_data(shared_data):
    """cpu_all.yaml plans every file of the folder, each listed, at 60% of the samples, in budget."""
    from autorig.data.build import load_config, plan_sources

    cfg = load_config(REPO / "configs" / "data" / "cpu_all.yaml")
    tasks, info = plan_sources(cfg)
    rig = info[1]
    assert rig["missing_roots"] == [] and rig["unlisted"] == [] and rig["files"] == 186
    samples = {k: sum((t.poses or cfg["poses"]["per_character"]) for t in tasks if t.source_kind == k)
               for k in ("anny", "real")}
    assert abs(samples["real"] / sum(samples.values()) - 0.6) < 0.01
    assert sum(samples.values()) <= 5000  # the config's 1.8 CPU-hour budget
    splits = Counter(t.split for t in tasks if t.source_kind == "real")
    assert splits == {"train": 131, "val": 27, "test": 28}


def test_shipped_config_without_shared_data(tmp_path):
    """A user's machine without ../shared: the rigged source is optional and recorded missing."""
    from autorig.data.build import load_config, plan_sources

    cfg = load_config(REPO / "configs" / "data" / "cpu_real.yaml",
                      [f"characters.sources.1.roots=[{tmp_path / 'no_shared'}]"])
    tasks, info = plan_sources(cfg)
    assert {t.kind for t in tasks} == {"anny"} and len(tasks) == 300
    assert info[1]["missing_roots"] == [str(tmp_path / "no_shared")]


# ------------------------------------------------------------------------------------ building


def _synthetic_character(task, rng, placed=True):
    from autorig.data.characters import Character

    rest, verts, faces, w, _ = make_character(int(rng.integers(100)), grid_mc=24)
    meta = {"placed_joints": ["LeftToeBase", "RightToeBase"]} if placed and task.kind != "anny" else {}
    return Character(id=task.id, rest_verts=verts.astype(np.float64), faces=faces.astype(np.int64),
                     weights=w, rest_joints=rest, source=f"synthetic:{task.kind}", licence="CC0-1.0", meta=meta)


def test_build_records_source_kind_placed_joints_and_per_source_counts(tmp_path, monkeypatch):
    from autorig.data import build
    from autorig.data.dataset import load_manifest, load_shard

    a = _files(tmp_path / "chars", ["p/one.glb", "p/two.glb", "q/three.glb"])
    (tmp_path / "split.yaml").write_text("designs:\n  one: {split: val, files: [p/one.glb]}\n"
                                         "  two: {split: test, files: [p/two.glb]}\n")
    cfg = _cfg(tmp_path, [{"kind": "anny", "count": 3},
                          {"kind": "rigged", "roots": [str(a), str(tmp_path / "gone")], "share": 0.5,
                           "split_list": "split.yaml", "optional": True}], per_character=2)
    cfg = build.apply_overrides(cfg, ["sdf.resolution=16", "mesh.max_vertices=400"])
    monkeypatch.setattr(build, "make_task_character", _synthetic_character)
    monkeypatch.setattr(build, "_init_worker", lambda c: build._WORKER.update(cfg=c, pose_sources={}))
    m = build.build_dataset(cfg, tmp_path / "ds", workers=1, progress=False)
    assert m["failed"] == {}
    # share 0.5 of 3 anny x 2 poses over 3 real files -> 2 poses each
    assert m["source_kinds"]["real"]["samples"] == 6 and m["source_kinds"]["anny"]["samples"] == 6
    real_ids = m["source_kinds"]["real"]["characters"]
    assert "rig_p__one" in real_ids["val"] and "rig_p__two" in real_ids["test"]
    assert sorted(sum(real_ids.values(), [])) == ["rig_p__one", "rig_p__two", "rig_q__three"]
    assert {k: v["characters"] for k, v in m["sources"]["rigged"]["splits"].items()} == \
        {k: len(v) for k, v in real_ids.items()}
    assert m["sources"]["rigged"]["splits"]["val"]["samples"] == 2 * len(real_ids["val"])
    assert m["missing"]["character_roots"] == [str(tmp_path / "gone")]
    assert m["missing"]["unlisted_character_files"] == ["q/three.glb"]
    assert m["character_sources"][1]["poses_per_character"] == 2
    for split in ("train", "val", "test"):
        for p in (tmp_path / "ds" / split).glob("*.npz"):
            d = load_shard(p)
            real = str(d["character"]).startswith("rig_")
            assert str(d["source_kind"]) == ("real" if real else "anny")
            assert d["joint_placed"].dtype == bool and d["joint_placed"].shape == (NUM_JOINTS,)
            assert sorted(np.nonzero(d["joint_placed"])[0]) == (sorted(TOES) if real else [])
    assert load_manifest(tmp_path / "ds")["content_hash"] == m["content_hash"]


def test_placed_mask_joins_the_attribute_and_the_meta_names():
    from autorig.data.build import placed_mask

    class C:
        meta = {"placed_joints": ["LeftToeBase"]}

    assert np.nonzero(placed_mask(C()))[0].tolist() == [JOINT_INDEX["LeftToeBase"]]
    c = C()
    c.placed = np.eye(NUM_JOINTS, dtype=bool)[3]
    assert np.nonzero(placed_mask(c))[0].tolist() == sorted([3, JOINT_INDEX["LeftToeBase"]])
    assert not c.placed[JOINT_INDEX["LeftToeBase"]]  # the character is not changed


# ------------------------------------------------------------------------------------ losses


def test_jointnet_loss_leaves_masked_joints_out():
    from autorig.models.jointnet import jointnet_loss

    g = torch.Generator().manual_seed(0)
    out = [torch.randn(2, NUM_JOINTS, 8, 8, 8, generator=g, requires_grad=True)]
    hm = torch.rand(2, NUM_JOINTS, 3, generator=g) * 7
    mask = torch.ones(2, NUM_JOINTS)
    mask[1, TOES] = 0
    full = jointnet_loss(out, hm, 1.0, integral_weight=0.5)
    ones = jointnet_loss(out, hm, 1.0, integral_weight=0.5, joint_mask=torch.ones(2, NUM_JOINTS))
    assert float(full.total.detach()) == float(ones.total.detach())
    masked = jointnet_loss(out, hm, 1.0, integral_weight=0.5, joint_mask=mask)
    assert abs(float(masked.total.detach()) - float(full.total.detach())) > 1e-6
    (grad,) = torch.autograd.grad(masked.total, out[0])
    assert float(grad[1, TOES].abs().max()) == 0.0 and float(grad[0, TOES].abs().max()) > 0
    # moving a masked joint's target changes nothing
    hm2 = hm.clone()
    hm2[1, TOES] += 3.0
    moved = jointnet_loss(out, hm2, 1.0, integral_weight=0.5, joint_mask=mask).total.detach()
    assert float(moved) == pytest.approx(float(masked.total.detach()), abs=1e-7)


def test_rotnet_loss_leaves_masked_joints_out():
    from autorig.geometry.kinematics import bind_joints_from_pose
    from autorig.geometry.rotations import axis_angle_to_matrix
    from autorig.models.rotnet import rotnet_loss

    rng = np.random.default_rng(1)
    gt = torch.as_tensor(axis_angle_to_matrix(rng.normal(0, 0.4, (3, NUM_JOINTS, 3))), dtype=torch.float32)
    pred = torch.as_tensor(axis_angle_to_matrix(rng.normal(0, 0.4, (3, NUM_JOINTS, 3))), dtype=torch.float32)
    pred.requires_grad_(True)
    joints = torch.as_tensor(rng.normal(0, 0.3, (3, NUM_JOINTS, 3)), dtype=torch.float32)
    gt_bind = bind_joints_from_pose(joints, gt, PARENTS)
    h = torch.ones(3)
    mask = torch.ones(3, NUM_JOINTS)
    mask[:, TOES] = 0
    full = rotnet_loss(pred, gt, joints, gt_bind, h)
    masked = rotnet_loss(pred, gt, joints, gt_bind, h, joint_mask=mask)
    assert abs(float(masked.total.detach()) - float(full.total.detach())) > 1e-6
    (grad,) = torch.autograd.grad(masked.total, pred)
    assert float(grad[:, TOES].abs().max()) == 0.0  # toes are leaves: nothing else depends on them
    assert float(grad[:, JOINT_INDEX["LeftFoot"]].abs().max()) > 0


def test_skin_loss_merges_masked_joints_into_the_parent():
    from autorig.models.skinnet import merge_placed_weights, soft_cross_entropy

    g = torch.Generator().manual_seed(2)
    logits = torch.randn(10, NUM_JOINTS, generator=g, requires_grad=True)
    logp = torch.log_softmax(logits, -1)
    target = torch.softmax(torch.randn(10, NUM_JOINTS, generator=g) * 3, -1)
    mask = torch.ones(10, NUM_JOINTS)
    mask[5:, TOES[0]] = 0
    batch = torch.tensor([0] * 5 + [1] * 5)
    full = soft_cross_entropy(logp, target, batch, 2)
    assert soft_cross_entropy(logp, target, batch, 2, joint_mask=torch.ones(10, NUM_JOINTS)).item() == full.item()
    masked = soft_cross_entropy(logp, target, batch, 2, joint_mask=mask)
    assert abs(masked.item() - full.item()) > 1e-6
    (grad,) = torch.autograd.grad(masked, logits)
    assert float(grad[5:, TOES[0]].abs().max()) < 1e-7 and float(grad[:5, TOES[0]].abs().max()) > 0
    merged = merge_placed_weights(target, mask)
    foot = JOINT_INDEX["LeftFoot"]
    torch.testing.assert_close(merged[5:, foot], target[5:, foot] + target[5:, TOES[0]])
    assert float(merged[5:, TOES[0]].abs().max()) == 0.0
    torch.testing.assert_close(merged.sum(-1), target.sum(-1))
    torch.testing.assert_close(merged[:5], target[:5])


# ------------------------------------------------------------------------------------ readers


def _kind_dataset(root: Path, resolution: int = 16) -> Path:
    """Synthetic shards: train anny + real, val one anny and one real (toes placed)."""
    for split, specs in {"train": [("anny_00000", 0), ("rig_a", 1)], "val": [("anny_00001", 2), ("rig_b", 3)]}.items():
        for cid, seed in specs:
            p = root / split / f"{cid}.npz"
            shard = write_shard(p, seed, poses=2, resolution=resolution)
            shard["character"] = np.str_(cid)
            shard["source_kind"] = np.str_("real" if cid.startswith("rig_") else "anny")
            shard["joint_placed"] = np.isin(np.arange(NUM_JOINTS), TOES) if cid.startswith("rig_") else \
                np.zeros(NUM_JOINTS, bool)
            np.savez_compressed(p, **shard)
    (root / "manifest.json").write_text(json.dumps({"content_hash": "kinds"}))
    return root


def test_source_kind_fallback_for_old_shards():
    from autorig.data.dataset import joint_placed, source_kind

    assert source_kind({"character": np.str_("anny_00003")}) == "anny"
    assert source_kind({"character": np.str_("rig_Knight")}) == "real"
    assert source_kind({"character": np.str_("mixamo_x")}) == "real"
    assert source_kind({"character": np.str_("synth000")}) == "unknown"
    assert source_kind({"character": np.str_("anny_0"), "source_kind": np.str_("real")}) == "real"
    assert not joint_placed({}).any() and joint_placed({}).shape == (NUM_JOINTS,)


def test_datasets_carry_kind_and_flip_the_joint_mask(tmp_path):
    from autorig.train.datasets import KIND_NAMES, JointNetDataset, RotNetDataset, SkinNetDataset

    root = _kind_dataset(tmp_path / "ds")
    p = root / "val" / "rig_b.npz"
    d = dict(np.load(p))
    d["joint_placed"] = np.eye(NUM_JOINTS, dtype=bool)[TOES[0]]  # one side only: the mirror must move it
    np.savez_compressed(p, **d)
    shards = sorted((root / "val").glob("*.npz"))
    for ds in (JointNetDataset(shards, resolution=16, augment=True, flip_prob=1.0),
               RotNetDataset(shards, augment=True, flip_prob=1.0), SkinNetDataset(shards, augment=True, flip_prob=1.0)):
        items = [ds[i] for i in range(len(ds))]
        assert [KIND_NAMES[int(it["kind"])] for it in items] == ["anny", "anny", "real", "real"]
        np.testing.assert_array_equal(items[0]["joint_mask"], np.ones(NUM_JOINTS, np.float32))
        expect = np.ones(NUM_JOINTS, np.float32)
        expect[np.asarray(FLIP_PERMUTATION)[TOES[0]]] = 0  # mirrored: the other side's toe
        np.testing.assert_array_equal(items[2]["joint_mask"], expect)


def test_rotnet_validation_reports_kinds_apart(tmp_path):
    import importlib.util

    from autorig.models.rotnet import build_rotnet
    from autorig.train import common
    from autorig.train.datasets import RotNetDataset, collate_dense
    from autorig.train.runtime import setup_runtime

    spec = importlib.util.spec_from_file_location("train_rotnet", REPO / "scripts" / "train_rotnet.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    root = _kind_dataset(tmp_path / "ds")
    rt = setup_runtime("cpu")
    torch.manual_seed(0)
    model = build_rotnet({"hidden": 32, "layers": 2})
    shards = sorted((root / "val").glob("*.npz"))
    ds = RotNetDataset(shards, noise_std=0.01)
    loader, _ = common.make_loader(ds, 3, rt, shuffle=False, seed=0, collate_fn=collate_dense)
    out = mod.validate(model, loader, rt)
    assert set(out) >= {"val/anny/angle_deg", "val/real/angle_deg", "val/kind_mean/angle_deg"}
    assert out["val/anny/angle_deg"] != out["val/real/angle_deg"]
    assert out["val/kind_mean/angle_deg"] == pytest.approx((out["val/anny/angle_deg"] + out["val/real/angle_deg"]) / 2)
    # each kind's mean is the mean over that kind's validation shards alone
    for kind, prefix in (("anny", "anny"), ("real", "rig")):
        sub = RotNetDataset([s for s in shards if s.stem.startswith(prefix)], noise_std=0.01)
        sub_loader, _ = common.make_loader(sub, 3, rt, shuffle=False, seed=0, collate_fn=collate_dense)
        alone = mod.validate(model, sub_loader, rt)
        assert alone[f"val/{kind}/angle_deg"] == pytest.approx(out[f"val/{kind}/angle_deg"], rel=1e-5)
        assert np.isnan(alone[f"val/{'real' if kind == 'anny' else 'anny'}/angle_deg"])


def _tune_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("tune_decoder", REPO / "scripts" / "tune_decoder.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _tune_decoder_setup(tmp_path, **config):
    """(scripts/tune_decoder.py as a module, the kinds dataset, a tiny JointNet checkpoint whose
    config is ``{"net", "model"}`` plus ``config``)."""
    from autorig.models.jointnet import JointNet
    from autorig.train.checkpoint import make_state, save_checkpoint

    root = _kind_dataset(tmp_path / "ds", resolution=16)
    torch.manual_seed(0)
    jn = JointNet(resolution=16, channels=4, stacks=1, depth=1, blocks=1, norm="group", sigma=2.0)
    ck = tmp_path / "jn.pt"
    save_checkpoint(ck, make_state(net="jointnet", model=jn, step=1, epoch=0,
                                   config={"net": "jointnet", "model": dict(jn.hparams), **config}))
    return _tune_module(), root, ck


def test_tune_decoder_reports_kinds(tmp_path, capsys):
    from autorig.train.checkpoint import load_checkpoint

    mod, root, ck = _tune_decoder_setup(tmp_path)
    assert mod.main(["--checkpoint", str(ck), "--data", str(root), "--samples", "1", "--out", str(tmp_path / "t.pt")]) == 0
    text = capsys.readouterr().out
    assert "anny" in text and "real" in text
    m = load_checkpoint(tmp_path / "t.pt")["metrics"]
    assert m["val_mpjpe_tuned_decoder"] == pytest.approx((m["val/anny/mpjpe_tuned_decoder"]
                                                          + m["val/real/mpjpe_tuned_decoder"]) / 2)


def test_tune_decoder_height_grid_measures_the_prior(tmp_path, capsys):
    from autorig.models.facingnet import FacingNet
    from autorig.train.checkpoint import load_checkpoint, make_state, save_checkpoint

    # a skeleton-decoding checkpoint whose prior predates the height term (bone lengths only)
    mod, root, ck = _tune_decoder_setup(
        tmp_path, loss={"symmetric_pairs": True},
        decode={"method": "skeleton", "prior": {"log_ratio_mean": [0.0] * NUM_JOINTS,
                                                "log_ratio_std": [1.0] * NUM_JOINTS}})
    fn = FacingNet(width=2, hidden=8, resolution=16)
    fck = tmp_path / "fn.pt"
    save_checkpoint(fck, make_state(net="facingnet", model=fn, step=1, epoch=0,
                                    config={"net": "facingnet", "model": dict(fn.hparams)}))
    out = tmp_path / "t.pt"
    assert mod.main(["--checkpoint", str(ck), "--data", str(root), "--samples", "1", "--out", str(out),
                     "--height"]) == 1                                   # needs --facing
    assert "needs --facing" in capsys.readouterr().err
    assert mod.main(["--checkpoint", str(ck), "--data", str(root), "--samples", "1", "--out", str(out),
                     "--facing", str(fck), "--height", "--tta", "off"]) == 0
    text = capsys.readouterr().out
    assert "no joint-height prior in the checkpoint" in text
    assert sum("'w_height'" in line for line in text.splitlines()) == 16   # HEIGHT_GRID, one view
    state = load_checkpoint(out)
    assert state["tuned_data_manifest_hash"] == "kinds"
    dec = state["config"]["decode"]
    assert dec["tta"] is False and dec["w_height"] in mod.HEIGHT_GRID["w_height"]
    cost = np.asarray(dec["prior"]["height_cost"])
    assert cost.shape == (NUM_JOINTS, 20) and (cost >= 0).all() and np.allclose(cost.min(1), 0.0)
    assert dec["prior"]["log_ratio_std"] == [1.0] * NUM_JOINTS           # the bone prior is kept
    # --cross: its own grid (w_cross against w_facenet), the height prior measured the same way
    out2 = tmp_path / "c.pt"
    assert mod.main(["--checkpoint", str(ck), "--data", str(root), "--samples", "1", "--out", str(out2),
                     "--cross"]) == 1
    assert "--cross needs --facing" in capsys.readouterr().err
    assert mod.main(["--checkpoint", str(ck), "--data", str(root), "--samples", "1", "--out", str(out2),
                     "--facing", str(fck), "--cross", "--tta", "off"]) == 0
    text = capsys.readouterr().out
    assert sum("'w_cross'" in line for line in text.splitlines()) == 12     # CROSS_GRID, one view
    dec = load_checkpoint(out2)["config"]["decode"]
    assert dec["w_cross"] in mod.CROSS_GRID["w_cross"] and dec["w_height"] == 0.5
    np.testing.assert_allclose(dec["prior"]["height_cost"], cost)
    # --elbow: the elbow cue and centring against w_len; one grid at a time
    out3 = tmp_path / "e.pt"
    assert mod.main(["--checkpoint", str(ck), "--data", str(root), "--samples", "1", "--out", str(out3),
                     "--facing", str(fck), "--elbow", "--cross"]) == 1
    assert "give one" in capsys.readouterr().err
    assert mod.main(["--checkpoint", str(ck), "--data", str(root), "--samples", "1", "--out", str(out3),
                     "--facing", str(fck), "--elbow", "--tta", "off"]) == 0
    text = capsys.readouterr().out
    assert sum("'w_elbow'" in line and "'centre_voxels'" in line for line in text.splitlines()) == 40
    dec = load_checkpoint(out3)["config"]["decode"]
    assert dec["w_elbow"] in mod.ELBOW_GRID["w_elbow"] and dec["centre_voxels"] in mod.ELBOW_GRID["centre_voxels"]
    assert dec["w_cross"] == 30.0
    # --descent: from the checkpoint's own decoder (the elbow grid's choice), one setting at a time
    out4 = tmp_path / "d.pt"
    assert mod.main(["--checkpoint", str(out3), "--data", str(root), "--samples", "2", "--out", str(out4),
                     "--facing", str(fck), "--descent", "--rounds", "1", "--tta", "off"]) == 0
    text = capsys.readouterr().out
    tried = [line for line in text.splitlines() if "round 1:" in line and "keep" not in line]
    from autorig.models.joint_decode import DecodeParams

    start = {**{k: getattr(DecodeParams(), k, 0.0) for k in mod.DESCENT_GRID}, **dec}
    assert len(tried) == sum(len(v) for v in mod.DESCENT_GRID.values()) - sum(
        start[k] in v for k, v in mod.DESCENT_GRID.items())     # every alternative once, the current one skipped
    assert "start:" in text and "halves" in text
    dec4 = load_checkpoint(out4)["config"]["decode"]
    assert all(dec4[k] in v or dec4[k] == start[k] for k, v in mod.DESCENT_GRID.items())
    np.testing.assert_allclose(dec4["prior"]["height_cost"], cost)


def _diagnose_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("diagnose_decoder", REPO / "scripts" / "diagnose_decoder.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_limb_outcomes_tell_swaps_from_duplicates_and_strays():
    """A knee on the other knee with its partner right is a swap, both knees on one is a
    duplicate, a knee on neither is elsewhere; a joint a rule placed is not scored."""
    from autorig.skeleton import JOINT_INDEX as J

    mod = _diagnose_module()
    gt = np.zeros((NUM_JOINTS, 3))
    for n, x in (("LeftLeg", 0.1), ("RightLeg", -0.1), ("LeftFoot", 0.1), ("RightFoot", -0.1),
                 ("LeftForeArm", 0.3), ("RightForeArm", -0.3), ("LeftHand", 0.5), ("RightHand", -0.5)):
        gt[J[n]] = (x, 0.0, 0.0)
    keep = np.ones(NUM_JOINTS, dtype=bool)
    pred = gt.copy()
    pred[J["LeftLeg"]] = gt[J["RightLeg"]]                        # left knee on the right knee: dup
    pred[J["LeftFoot"]], pred[J["RightFoot"]] = gt[J["RightFoot"]], gt[J["LeftFoot"]]   # swap both
    pred[J["LeftHand"]] = (0.5, 0.4, 0.0)                         # on neither hand
    got = dict(((p, side), k) for (p, k), side in zip(mod.limb_outcomes(pred, gt, 1.0, keep), [0, 1] * 4))
    assert got[("Leg", 0)] == "dup" and got[("Leg", 1)] == "ok"
    assert got[("Foot", 0)] == "swap" and got[("Foot", 1)] == "swap"
    assert got[("ForeArm", 0)] == "ok" and got[("Hand", 0)] == "elsewhere" and got[("Hand", 1)] == "ok"
    keep[J["LeftHand"]] = False
    assert ("Hand", "elsewhere") not in mod.limb_outcomes(pred, gt, 1.0, keep)


def test_diagnose_decoder_reports_both_kinds_and_every_character(tmp_path, capsys):
    from autorig.models.facingnet import FacingNet
    from autorig.train.checkpoint import make_state, save_checkpoint

    _, root, ck = _tune_decoder_setup(
        tmp_path, loss={"symmetric_pairs": True},
        decode={"method": "skeleton", "w_facenet": 3.0, "prior": {"log_ratio_mean": [0.0] * NUM_JOINTS,
                                                                  "log_ratio_std": [1.0] * NUM_JOINTS}})
    fn = FacingNet(width=2, hidden=8, resolution=16)
    fck = tmp_path / "fn.pt"
    save_checkpoint(fck, make_state(net="facingnet", model=fn, step=1, epoch=0,
                                    config={"net": "facingnet", "model": dict(fn.hparams)}))
    mod = _diagnose_module()
    out = tmp_path / "r.json"
    assert mod.main(["--checkpoint", str(ck), "--facing", str(fck), "--data", str(root), "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    shards = sorted((root / "val").glob("*.npz"))
    assert set(rep["kinds"]) == {"anny", "real"} and len(rep["characters"]) == len(shards)
    assert sum(f["poses"] for f in rep["kinds"].values()) == sum(f["poses"] for f in rep["characters"].values())
    for f in rep["kinds"].values():
        assert f["mpjpe"] > 0 and f["oracle"] > 0 and "true_facing" in f and 0 <= f["agree_facingnet"] <= 1
        for shares in f["limbs"].values():
            assert all(0 <= v <= 1 for v in shares.values()) and sum(shares.values()) <= 1 + 1e-9
    assert "anny" in capsys.readouterr().out
    # bad input: one line, exit 1, nothing written
    bad = tmp_path / "bad.json"
    assert mod.main(["--checkpoint", str(fck), "--data", str(root), "--out", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("diagnose_decoder: error:") and err.strip().count("\n") == 0 and not bad.exists()


# ------------------------------------------------------------------------------------ evaluation


def test_evaluation_leaves_placed_joints_out_and_groups_rows(tmp_path):
    from autorig.evaluate import runner

    root = _kind_dataset(tmp_path / "ds")
    samples = list(runner.iter_samples(root, "val"))
    assert [s.source_kind for s in samples] == ["anny", "anny", "real", "real"]
    assert samples[0].valid.all() and not samples[2].valid[TOES].any() and samples[2].valid.sum() == NUM_JOINTS - 2

    class Shifted(runner.GTJointsMethod):
        """GT joints with the toes 0.3 heights off: only the toes' errors differ."""
        name = "shifted"

        def predict(self, sample):
            p = super().predict(sample)
            p.joints = np.asarray(p.joints, np.float64).copy()
            p.joints[TOES] += 0.3 * sample.height
            return p

    tol = runner.M.local_shape_diameter(samples[2].verts, samples[2].faces, samples[2].joints)
    real_score, _ = runner.score(samples[2], Shifted().predict(samples[2]), tol)
    anny_score, _ = runner.score(samples[0], Shifted().predict(samples[0]),
                                 runner.M.local_shape_diameter(samples[0].verts, samples[0].faces, samples[0].joints))
    assert real_score["mpjpe"] == pytest.approx(0.0, abs=1e-6)  # the placed toes are not scored
    assert anny_score["mpjpe"] > 0.02

    samples[1].clip, samples[1].frame = "bvh:cmu/01_01.bvh", 0  # a mocap clip's calibration T-pose
    samples[3].clip = "rest:apose"
    assert [runner.is_tpose_input(s) for s in samples] == [False, True, False, True]
    records = runner.evaluate(samples, [Shifted()])
    groups, counts = runner.summarise_groups(records)
    assert list(groups["shifted"]) == ["anny", "real", "T-pose"]
    assert counts["shifted"] == {"anny": 2, "real": 2, "T-pose": 2}
    assert groups["shifted"]["real"]["mpjpe"] == pytest.approx(0.0, abs=1e-6)
    assert groups["shifted"]["anny"]["mpjpe"] > 0.02
    runner.write_outputs(records, tmp_path / "out", plots=False)
    table = (tmp_path / "out" / "table.md").read_text()
    assert "shifted · anny (2)" in table and "shifted · real (2)" in table and "shifted · T-pose (2)" in table
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert set(summary["groups"]["shifted"]) == {"anny", "real", "T-pose"}
    header = (tmp_path / "out" / "per_sample.csv").read_text().splitlines()[0]
    assert "source_kind" in header and "tpose_input" in header


# ------------------------------------------------------------------------------------ shared data


def test_tiny_real_build_on_shared_data(shared_data, tmp_path):
    """Two real files of the shipped split list build with their listed split, kind and placed toes."""
    pytest.importorskip("ufbx")
    from autorig.data.build import build_dataset, load_config
    from autorig.data.dataset import load_shard

    root = tmp_path / "chars"
    for rel in ("quaternius_rig/Goblin.fbx", "mixamo_named/AnimatedHuman.fbx"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).symlink_to(shared_data / "characters" / rel)
    cfg = load_config(REPO / "configs" / "data" / "cpu_real.yaml",
                      ["characters.sources=[{kind: rigged, roots: [%s], poses: 2, split_list: real_characters.yaml,"
                       " licence: CC0-1.0}]" % root, "poses.bvh_roots=[]", "sdf.resolution=24",
                       "mesh.max_vertices=800", "characters.stylised_fraction=0", "workers=1"])
    m = build_dataset(cfg, tmp_path / "ds", workers=1, progress=False)
    assert m["failed"] == {}
    assert m["source_kinds"]["real"]["characters"]["val"] == ["rig_quaternius_rig__Goblin"]
    assert m["source_kinds"]["real"]["characters"]["test"] == ["rig_mixamo_named__AnimatedHuman"]
    gob = load_shard(tmp_path / "ds" / "val" / "rig_quaternius_rig__Goblin.npz")
    from autorig.skeleton import JOINT_NAMES

    placed = [JOINT_NAMES[j] for j in np.nonzero(gob["joint_placed"])[0]]
    assert str(gob["source_kind"]) == "real" and {"LeftToeBase", "RightToeBase"} <= set(placed)  # a rig without toes
    assert sorted(placed) == sorted(m["placed_joints"]["rig_quaternius_rig__Goblin"])
    hum = load_shard(tmp_path / "ds" / "test" / "rig_mixamo_named__AnimatedHuman.npz")
    assert not hum["joint_placed"].any()  # a Mixamo rig has its toes


def test_validation_subset_is_shared_between_kinds():
    from autorig.train.common import spread_subset

    kinds = [0] * 90 + [1] * 10
    idx = spread_subset(kinds, 20)
    assert len(idx) == 20 and idx == sorted(set(idx))
    assert sum(1 for i in idx if kinds[i] == 1) == 10 and idx[0] == 0 and idx[-1] == 99
    idx = spread_subset(kinds, 30)  # the small kind gives what it lacks to the other
    assert sum(1 for i in idx if kinds[i] == 1) == 10 and len(idx) == 30
    assert spread_subset(kinds, 500) == list(range(100))


def test_metric_logger_extends_an_older_header_on_resume(tmp_path):
    import csv

    from autorig.train.logger import MetricLogger

    log = MetricLogger(tmp_path, tensorboard=False)
    log.log({"epoch": 0, "val_mpjpe": 0.5}, 1)
    log.close()
    log = MetricLogger(tmp_path, tensorboard=False, resume=True)
    log.log({"epoch": 1, "val_mpjpe": 0.4, "val/real/mpjpe": 0.7}, 2)
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv", newline="")))
    assert [r["val_mpjpe"] for r in rows] == ["0.5", "0.4"]
    assert [r["val/real/mpjpe"] for r in rows] == ["", "0.7"] and float(rows[0]["epoch"]) == 0


@pytest.mark.parametrize("net,extra,metric", [
    ("jointnet", ["model.resolution=16", "model.channels=4", "model.depth=1", "model.sigma=2.0",
                  "train.val_max_batches=1"], "mpjpe"),
    ("rotnet", ["model.hidden=32", "model.layers=2"], "angle_deg"),
    ("skinnet", ["model.channels=8", "model.layers=1", "model.global_channels=8", "model.head=[16]"], "l1"),
])
def test_trainers_log_anny_and_real_rows(net, extra, metric, tmp_path):
    """One step of each trainer on anny + real shards (toes placed): both kinds' rows are finite,
    also when JointNet validates on a limited number of batches (val shards sort anny first)."""
    import csv
    import os
    import subprocess

    root = _kind_dataset(tmp_path / "ds")
    out = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "scripts" / f"train_{net}.py"), "--config", str(REPO / "configs" / f"{net}.yaml"),
           f"data.root={root}", f"out_dir={out}", "threads=1", "seed=1", "train.tensorboard=false",
           "train.batch_size=2", "train.epochs=1", "train.max_steps=1"] + extra
    r = subprocess.run(cmd, cwd=REPO, env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    row = list(csv.DictReader(open(out / "metrics.csv", newline="")))[-1]
    for kind in ("anny", "real", "kind_mean"):
        assert np.isfinite(float(row[f"val/{kind}/{metric}"])), (kind, row)


def test_descent_keeps_only_moves_that_help_both_halves():
    mod = _tune_module()
    kinds = np.array(["anny"] * 4 + ["real"] * 4)
    chars = ["a0", "a0", "a1", "a1", "r0", "r1", "r2", "r3"]
    halves = mod.halves_of(chars, list(kinds))
    # each kind's characters alternate between the halves; poses of a character stay together
    assert halves.tolist() == [0, 0, 1, 1, 0, 1, 0, 1]
    base = np.full(8, 0.05)

    def score(cfg):
        e = base.copy()
        e -= 0.002 * (cfg["a"] == 1)                      # helps every pose: kept
        if cfg["b"] == 1:                                 # a big gain on one half, a loss on the other
            e[halves == 0] -= 0.01
            e[halves == 1] += 0.001
        e -= 0.0001 * (cfg["c"] == 1)                     # below min_gain
        return e

    lines = []
    cfg, err = mod.coordinate_descent(score, {"a": 0, "b": 0, "c": 0}, {"a": (0, 1), "b": (0, 1), "c": (0, 1)},
                                      halves, kinds, min_gain=3e-4, rounds=3, log=lines.append)
    assert cfg == {"a": 1, "b": 0, "c": 0}
    np.testing.assert_allclose(err, score(cfg))
    assert mod.kinds_mean(err, kinds) == pytest.approx(0.048)
    # the current value is never re-scored (a=0 only in the second pass, after a=1 was kept), and
    # the search stops after a pass with no move
    assert [line.split(":")[0] for line in lines if "a=0" in line] == ["round 2"]
    assert not any(line.startswith("round 3") for line in lines)


def test_kinds_mean_weighs_kinds_equally():
    mod = _tune_module()
    err = np.array([1.0, 1.0, 1.0, 3.0])
    kinds = np.array(["anny", "anny", "anny", "real"])
    assert mod.kinds_mean(err, kinds) == pytest.approx(2.0)
    assert mod.kinds_mean(err, kinds, np.array([True, False, False, False])) == pytest.approx(1.0)


def test_descent_with_an_empty_half_votes_on_the_other():
    mod = _tune_module()
    kinds = np.array(["anny", "real"])
    halves = mod.halves_of(["a0", "r0"], list(kinds))
    assert halves.tolist() == [0, 0] and np.isnan(mod.kinds_mean(np.ones(2), kinds, halves == 1))
    cfg, _ = mod.coordinate_descent(lambda c: np.full(2, 0.05 - 0.01 * c["a"]), {"a": 0}, {"a": (1,)},
                                    halves, kinds, log=lambda line: None)
    assert cfg == {"a": 1}
