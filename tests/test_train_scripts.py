"""The training scripts end to end: 2-process torchrun (gloo, CPU), --resume exactness, load_model.

They run on small synthetic shards (tests/_synthetic_shards.py, the DESIGN.md format) with shrunken
models, so the trainers' mechanics are tested in seconds; learning itself is tested per network in
tests/test_models_*.py on the real tiny dataset.
"""
from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _synthetic_shards import make_dataset  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

SMALL = {
    "jointnet": ["model.resolution=16", "model.channels=4", "model.depth=1", "model.sigma=2.0",
                 "train.batch_size=4"],
    "rotnet": ["model.hidden=32", "model.layers=2", "train.batch_size=4"],
    "skinnet": ["model.channels=8", "model.layers=1", "model.global_channels=8", "model.head=[16]",
                "train.batch_size=4"],
    "facingnet": ["model.resolution=32", "model.width=2", "model.hidden=8", "train.batch_size=4"],
}


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory) -> Path:
    # 3 train characters x 4 poses = 12 samples: 3 steps per epoch at batch 4 (2 per rank under DDP)
    return make_dataset(tmp_path_factory.mktemp("synth"), n_train=3, n_val=1, poses=4, resolution=32)


def _run(net: str, root: Path, out: Path, extra: list[str], nproc: int = 1, resume: bool = False):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    script = str(REPO / "scripts" / f"train_{net}.py")
    args = ["--config", str(REPO / "configs" / f"{net}.yaml")] + (["--resume"] if resume else [])
    args += [f"data.root={root}", f"out_dir={out}", "threads=1", "seed=3", "train.tensorboard=false"]
    args += SMALL[net] + extra
    if nproc > 1:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}", script]
    else:
        cmd = [sys.executable, script]
    r = subprocess.run(cmd + args, cwd=REPO, env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


def _steps(out: Path) -> dict[int, float]:
    with open(out / "steps.csv", newline="") as f:
        return {int(r["step"]): float(r["loss"]) for r in csv.DictReader(f)}


@pytest.mark.slow
@pytest.mark.parametrize("net", ["jointnet", "rotnet", "skinnet", "facingnet"])
def test_torchrun_two_processes_writes_checkpoints(net, synth_root, tmp_path):
    out = tmp_path / "run"
    r = _run(net, synth_root, out, ["train.epochs=2"], nproc=2)
    assert "x2" in r.stdout  # both ranks joined the gloo group
    for name in ("last.pt", "best.pt"):
        st = torch.load(out / name, weights_only=True)
        assert st["net"] == net
    st = torch.load(out / "last.pt", weights_only=True)
    # 12 samples / 2 ranks = 6 per rank: 2 batches of 4 per epoch (RotNet drops the last partial
    # batch, as BatchNorm needs more than one sample: 1 per epoch; so does FacingNet)
    assert st["epoch"] == 2 and st["step"] == (2 if net in ("rotnet", "facingnet") else 4)
    assert st["data_manifest_hash"].startswith("synthetic")
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and all(float(r["train_loss"]) > 0 for r in rows)
    from autorig.models import load_model

    model = load_model(out / "best.pt")
    assert not model.training


@pytest.mark.slow
@pytest.mark.parametrize("net", ["jointnet", "rotnet", "skinnet", "facingnet"])
def test_resume_continues_exactly(net, synth_root, tmp_path):
    """2 steps, stop (mid-epoch), --resume to step 5 (crossing an epoch boundary), against an
    uninterrupted 5-step run: the losses of steps 3-5 must agree to 1e-6."""
    a, b = tmp_path / "straight", tmp_path / "resumed"
    _run(net, synth_root, a, ["train.epochs=3", "train.max_steps=5"])
    _run(net, synth_root, b, ["train.epochs=3", "train.max_steps=2"])
    st = torch.load(b / "last.pt", weights_only=True)
    assert (st["step"], st["epoch"], st["epoch_step"]) == (2, 0, 2)
    # the resumed run also validates + checkpoints after every step (val_every_steps=1): neither
    # that nor the restart may change the training trajectory
    r = _run(net, synth_root, b, ["train.epochs=3", "train.max_steps=5", "train.val_every_steps=1"], resume=True)
    assert "resumed from" in r.stdout
    la, lb = _steps(a), _steps(b)
    assert sorted(lb) == [1, 2, 3, 4, 5]
    diffs = [abs(la[s] - lb[s]) for s in (3, 4, 5)]
    print(f"{net} resume: |loss diff| at steps 3-5 = {diffs}")
    assert max(diffs) <= 1e-6
    assert torch.load(b / "last.pt", weights_only=True)["step"] == 5
    with open(b / "metrics.csv", newline="") as f:
        assert [int(float(r["step"])) for r in csv.DictReader(f)] == [2, 3, 4, 5]


@pytest.mark.parametrize("net", ["rotnet", "skinnet"])
def test_init_from_starts_from_the_source_weights(net, synth_root, tmp_path):
    """train.init_from: the first step's loss equals the source run's loss at its own next
    step's input weights, i.e. training starts from the source's weights; a run from scratch
    with the same seed starts elsewhere. A checkpoint of another network is one error line."""
    src, ft, scratch = tmp_path / "src", tmp_path / "ft", tmp_path / "scratch"
    _run(net, synth_root, src, ["train.epochs=3", "train.max_steps=3"])
    # lr 0: the weights never move, so every logged loss is that of the initial weights
    _run(net, synth_root, ft, ["train.epochs=1", "train.max_steps=2", "train.lr=0",
                               f"train.init_from={src / 'last.pt'}"])
    _run(net, synth_root, scratch, ["train.epochs=1", "train.max_steps=2", "train.lr=0"])
    w_src = torch.load(src / "last.pt", weights_only=True)["model"]
    w_ft = torch.load(ft / "last.pt", weights_only=True)["model"]
    w_scr = torch.load(scratch / "last.pt", weights_only=True)["model"]
    params = [k for k, v in w_src.items() if v.is_floating_point() and "running" not in k]
    assert all(torch.equal(w_src[k], w_ft[k]) for k in params)
    assert not all(torch.equal(w_src[k], w_scr[k]) for k in params)
    assert _steps(ft)[1] != _steps(scratch)[1]

    other = "rotnet" if net == "skinnet" else "skinnet"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    args = [sys.executable, str(REPO / "scripts" / f"train_{net}.py"), "--config", str(REPO / "configs" / f"{net}.yaml"),
            f"data.root={synth_root}", f"out_dir={tmp_path / 'bad'}", "threads=1", "train.tensorboard=false",
            f"train.init_from={REPO / 'autorig' / 'weights' / (other + '.pt')}", *SMALL[net]]
    r = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode != 0
    assert "init_from" in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr[-2000:]


@pytest.mark.parametrize("net", ["facingnet", "jointnet"])
def test_extra_train_roots_add_their_training_split_and_their_hash(net, synth_root, tmp_path):
    """data.extra_train_roots: another dataset's training shards join the training set (its validation
    split is never read), and the checkpoint's data manifest hash covers both datasets."""
    import hashlib
    import json

    extra = make_dataset(tmp_path / "extra", n_train=2, n_val=1, poses=4, resolution=32)
    (extra / "manifest.json").write_text(json.dumps({"content_hash": "extra-2"}))
    (extra / "val" / "synth100.npz").write_bytes(b"not a shard")      # would fail if it were read
    r = _run(net, synth_root, tmp_path / "out", ["train.epochs=1", "train.max_steps=1",
                                                 f"data.extra_train_roots=[{extra}]"])
    n_train = (3 + 2) * 4       # characters x poses
    assert f"{n_train} train" in r.stdout, r.stdout[-2000:]
    st = torch.load(tmp_path / "out" / "last.pt", weights_only=True)
    base = json.loads((synth_root / "manifest.json").read_text())["content_hash"]
    assert st["data_manifest_hash"] == "sha256:" + hashlib.sha256(f"{base}\nextra-2".encode()).hexdigest()
    # one root: the hash is that root's own, as before
    from autorig.train.checkpoint import manifest_hash

    assert manifest_hash([str(synth_root)]) == manifest_hash(str(synth_root)) == base


def _training_state(repo, *args, env=None):
    import os
    import subprocess

    return subprocess.run(["bash", str(repo / "scripts" / "training_state.sh"), *args], capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, check=True).stdout


def test_training_state_restores_only_into_its_own_stage(tmp_path):
    """The committed state names its stage: a new machine resumes that stage's runs, and a finished
    stage's checkpoints never become the start of another stage's run."""
    import shutil

    repo = tmp_path / "repo"
    (repo / "scripts").mkdir(parents=True)
    shutil.copy(REPO / "scripts" / "training_state.sh", repo / "scripts")
    run = tmp_path / "runs" / "sides"
    (run / "jointnet").mkdir(parents=True)
    (run / "jointnet" / "last.pt").write_bytes(b"sides-jointnet")
    (run / "jointnet" / "metrics.csv").write_text("step\n1\n")
    (run / "facingnet").mkdir()
    (run / "facingnet" / "last.pt").write_bytes(b"x" * (2 << 20))          # 2 MB: over MAX_MB=1
    out = _training_state(repo, "save", str(run), env={"MAX_MB": "1"})
    assert "not saved" in out and "facingnet" in out
    assert (repo / "training" / "STAGE").read_text().strip() == "sides"
    assert (repo / "training" / "jointnet.pt").read_bytes() == b"sides-jointnet"
    assert not (repo / "training" / "facingnet.pt").exists()

    fresh = tmp_path / "machine2" / "sides"
    _training_state(repo, "restore", str(fresh))
    assert (fresh / "jointnet" / "last.pt").read_bytes() == b"sides-jointnet"
    assert (fresh / "jointnet" / "metrics.csv").read_text() == "step\n1\n"
    other = tmp_path / "machine2" / "extra"
    assert "nothing restored" in _training_state(repo, "restore", str(other))
    assert not other.exists()

    # saving another stage replaces the whole state
    run2 = tmp_path / "runs" / "extra"
    (run2 / "rotnet").mkdir(parents=True)
    (run2 / "rotnet" / "last.pt").write_bytes(b"extra-rotnet")
    _training_state(repo, "save", str(run2))
    assert (repo / "training" / "STAGE").read_text().strip() == "extra"
    assert sorted(p.name for p in (repo / "training").iterdir()) == ["STAGE", "rotnet.pt"]
