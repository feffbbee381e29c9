"""Training plumbing: config profiles/overrides, weights_only checkpoints, RNG state, sampler, load_model."""
from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
import torch

from autorig.errors import InputError
from autorig.models import load_model
from autorig.train.checkpoint import load_checkpoint, make_state, rng_state, save_checkpoint, set_rng_state
from autorig.train.config import load_config
from autorig.train.datasets import EpochSampler

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("net", ["jointnet", "rotnet", "skinnet"])
def test_shipped_configs_have_both_profiles(net):
    cpu = load_config(REPO / "configs" / f"{net}.yaml")
    paper = load_config(REPO / "configs" / f"{net}.yaml", ["profile=paper"])
    assert cpu["profile"] == "cpu" and paper["profile"] == "paper"
    lr, bs = {"jointnet": (3e-4, 4), "rotnet": (1e-3, 128), "skinnet": (1e-4, 4)}[net]
    assert paper["train"]["optimizer"] == "adam"
    assert paper["train"]["lr"] == pytest.approx(lr) and paper["train"]["batch_size"] == bs
    if net == "jointnet":
        assert paper["model"]["resolution"] == 88 and paper["model"]["channels"] == 24
        assert paper["model"]["stacks"] == 2 and paper["model"]["sigma"] == 4.5


def test_wide_profile_is_the_labelled_sides_network_at_twice_the_width():
    """cpu_wide must stay a network the pipeline reads as it reads cpu_sides (labelled sides, turned
    to face +Z, argmax): only its width, facing jitter and schedule differ."""
    sides = load_config(REPO / "configs" / "jointnet.yaml", ["profile=cpu_sides"])
    wide = load_config(REPO / "configs" / "jointnet.yaml", ["profile=cpu_wide"])
    assert wide["model"]["channels"] == 2 * sides["model"]["channels"] == 32
    for k in ("resolution", "stacks", "depth", "sigma", "stem", "norm"):
        assert wide["model"][k] == sides["model"][k], k
    assert wide["loss"]["symmetric_pairs"] is False and wide["augment"]["yaw90"] is False
    assert wide["decode"]["canonical"] is True and wide["decode"]["method"] == "argmax"
    assert wide["train"]["init_from"] is None     # from scratch: the narrow weights do not fit


def test_overrides_are_typed_and_checked(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("profile: a\nx: 1\nsub: {lr: 0.1, name: n}\nprofiles:\n  a: {x: 2}\n  b: {x: 3, sub: {lr: 0.5}}\n")
    assert load_config(p)["x"] == 2
    c = load_config(p, ["profile=b", "sub.name=hello", "x=7"])
    assert c["x"] == 7 and c["sub"] == {"lr": 0.5, "name": "hello"}  # override beats profile beats base
    assert load_config(p, ["sub.lr=1e-3"])["sub"]["lr"] == pytest.approx(1e-3)
    assert load_config(p, ["x=null"])["x"] is None
    with pytest.raises(InputError, match="unknown config key"):
        load_config(p, ["sub.lrr=1"])
    with pytest.raises(InputError, match="unknown profile"):
        load_config(p, ["profile=gpu"])
    with pytest.raises(InputError, match="key=value"):
        load_config(p, ["x"])


def test_checkpoint_roundtrip_with_weights_only(tmp_path):
    from autorig.models.rotnet import RotNet

    torch.manual_seed(0)
    net = RotNet(hidden=32, layers=2)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    net(torch.randn(8, 22, 3)).sum().backward()
    opt.step()
    cfg = {"model": {"hidden": 32, "layers": 2, "dropout": 0.1}, "train": {"lr": 1e-3}}
    state = make_state(net="rotnet", model=net, optimizer=opt, step=5, epoch=1, config=cfg, data_root=str(tmp_path))
    path = save_checkpoint(tmp_path / "ck" / "last.pt", state)
    assert not list(path.parent.glob("*.tmp"))  # atomic write leaves no temp file
    st = torch.load(path, weights_only=True)
    assert st["step"] == 5 and st["config"] == cfg and isinstance(st["git_revision"], str)
    model = load_model(path)
    assert not model.training  # rebuilt in eval mode
    x = torch.randn(4, 22, 3)
    net.eval()
    torch.testing.assert_close(model(x), net(x))
    with pytest.raises(InputError, match="not a jointnet"):
        load_model(path, "jointnet")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(TypeError):
        save_checkpoint(tmp_path / "bad.pt", {"obj": object()})


def test_rng_state_restores_all_three_generators():
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    st = rng_state()
    a = (random.random(), np.random.rand(), torch.rand(1).item(), np.random.randn())
    # through a weights_only save/load, as in a checkpoint
    import io

    buf = io.BytesIO()
    torch.save(st, buf)
    buf.seek(0)
    set_rng_state(torch.load(buf, weights_only=True))
    b = (random.random(), np.random.rand(), torch.rand(1).item(), np.random.randn())
    assert a == b


def test_epoch_sampler_shards_and_resumes():
    full = list(EpochSampler(10, seed=4, shuffle=True))
    assert sorted(full) == list(range(10))
    s = EpochSampler(10, seed=4, shuffle=True)
    s.set_epoch(0, start=3)
    assert list(s) == full[3:]
    s.set_epoch(1)
    assert list(s) != full  # a new order each epoch
    r0 = EpochSampler(10, seed=4, rank=0, world_size=2)
    r1 = EpochSampler(10, seed=4, rank=1, world_size=2)
    assert sorted(list(r0) + list(r1)) == list(range(10))
    assert len(list(EpochSampler(7, rank=1, world_size=2))) == 4  # padded like DistributedSampler


def test_curves_against_cpu_hours_accumulate_the_logged_cpu_time(tmp_path):
    """A resumed run keeps adding segments: the x axis is their cumulative CPU time; rows logged
    without it count their wall time."""
    from autorig.train.plots import cpu_hours, plot_curves

    rows = [{"step": "500", "cpu_s": "1800", "time_s": "900"}, {"step": "1000", "cpu_s": "3600", "time_s": "1900"},
            {"step": "1500", "time_s": "1800"}]
    assert cpu_hours(rows) == [0.5, 1.5, 2.0]
    csv = tmp_path / "metrics.csv"
    csv.write_text("step,train_loss,cpu_s,time_s,val_mpjpe\n500,0.1,1800,900,0.05\n1000,0.08,3600,1900,0.04\n")
    out = plot_curves(csv, tmp_path / "c.png", ["val_mpjpe"], x="cpu_hours")
    assert out.stat().st_size > 1000
    import pytest

    with pytest.raises(ValueError):
        plot_curves(csv, tmp_path / "d.png", ["val_mpjpe"], x="minutes")


def test_a_chain_of_runs_starts_each_where_the_one_before_ended(tmp_path):
    """A run fine-tuned from another continues its steps and CPU-hours on the curve."""
    from autorig.train.plots import chained_runs, plot_curves

    a = [{"step": "500", "cpu_s": "1800"}, {"step": "1000", "cpu_s": "1800"}]
    b = [{"step": "200", "cpu_s": "3600"}, {"step": "400", "cpu_s": "720"}]
    (sa, ha), (sb, hb) = chained_runs([a, b])
    assert sa == [500.0, 1000.0] and ha == [0.5, 1.0]
    assert sb == [1200.0, 1400.0] and hb == [2.0, 2.2]
    for name, rows in (("a", a), ("b", b)):
        (tmp_path / f"{name}.csv").write_text("step,cpu_s,train_loss,val_mpjpe\n" + "".join(
            f"{r['step']},{r['cpu_s']},0.1,0.05\n" for r in rows))
    out = plot_curves([tmp_path / "a.csv", tmp_path / "b.csv"], tmp_path / "c.png", ["val_mpjpe"],
                      x="cpu_hours", labels=["a", "b"])
    assert out.stat().st_size > 1000
    import pytest

    with pytest.raises(ValueError, match="labels"):
        plot_curves([tmp_path / "a.csv"], tmp_path / "d.png", ["val_mpjpe"], labels=["a", "b"])
