"""Small pieces the three training scripts share (so each script stays a readable loop)."""
from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from .checkpoint import load_checkpoint, make_state, save_checkpoint, set_rng_state
from .config import load_config
from .datasets import EpochSampler
from .runtime import Runtime


def parse_args(argv=None, description: str = "") -> tuple[dict, argparse.Namespace]:
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--config", required=True, help="configs/<net>.yaml")
    ap.add_argument("--resume", action="store_true", help="continue from OUT_DIR/last.pt")
    ap.add_argument("overrides", nargs="*", help="key=value overrides, e.g. profile=paper train.lr=1e-4")
    args = ap.parse_args(argv)
    return load_config(args.config, args.overrides), args


def make_loader(dataset, batch_size: int, rt: Runtime, *, shuffle: bool, seed: int, collate_fn,
                num_workers: int = 0, drop_last: bool = False) -> tuple[DataLoader, EpochSampler]:
    sampler = EpochSampler(len(dataset), seed=seed, rank=rt.rank, world_size=rt.world_size, shuffle=shuffle)
    loader = DataLoader(dataset, batch_size=batch_size, sampler=sampler, collate_fn=collate_fn,
                        num_workers=num_workers, drop_last=drop_last, pin_memory=rt.cuda,
                        persistent_workers=False,
                        # its own generator: creating a loader iterator then draws no numbers from the
                        # global torch RNG, which stays reserved for the model (dropout), so a resumed
                        # run's RNG is exactly where the uninterrupted run's was.
                        generator=torch.Generator().manual_seed(int(seed)))
    return loader, sampler


def steps_per_epoch(n_items: int, batch_size: int, rt: Runtime, drop_last: bool = False) -> int:
    per_rank = math.ceil(n_items / rt.world_size)
    return per_rank // batch_size if drop_last else math.ceil(per_rank / batch_size)


def make_optimizer(model: torch.nn.Module, tc: dict) -> torch.optim.Optimizer:
    name = str(tc.get("optimizer", "adam")).lower()
    if name == "adam":
        return torch.optim.Adam(model.parameters(), lr=float(tc["lr"]), weight_decay=float(tc.get("weight_decay", 0.0)))
    if name == "adamw":
        return torch.optim.AdamW(model.parameters(), lr=float(tc["lr"]), weight_decay=float(tc.get("weight_decay", 0.0)))
    raise ValueError(f"unknown optimizer {name!r}")


def make_scheduler(opt, tc: dict, total_steps: int):
    """``cosine`` (to ``min_lr_ratio`` x lr over the run, after ``warmup_steps``), ``step``
    (x ``gamma`` every ``step_epochs`` worth of steps) or ``none``; stepped per iteration."""
    kind = str(tc.get("scheduler", "none")).lower()
    warm = int(tc.get("warmup_steps", 0))
    floor = float(tc.get("min_lr_ratio", 0.05))
    total = max(int(total_steps), 1)

    def cosine(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        t = min((step - warm) / max(total - warm, 1), 1.0)
        return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * t))

    if kind == "cosine":
        return torch.optim.lr_scheduler.LambdaLR(opt, cosine)
    if kind == "step":
        every = max(int(tc.get("step_size_steps", total // 3 or 1)), 1)
        return torch.optim.lr_scheduler.StepLR(opt, step_size=every, gamma=float(tc.get("gamma", 0.5)))
    if kind == "none":
        return torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0)
    raise ValueError(f"unknown scheduler {kind!r}")


class StepLog:
    """Per-step training loss to ``steps.csv`` (exact repr, so resumed runs can be compared)."""

    def __init__(self, out_dir: Path, enabled: bool, resume: bool):
        self.path = Path(out_dir) / "steps.csv"
        self.enabled = enabled
        if enabled:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if not (resume and self.path.is_file()):
                with open(self.path, "w", newline="") as f:
                    csv.writer(f).writerow(["step", "epoch", "loss", "lr"])

    def log(self, step: int, epoch: int, loss: float, lr: float) -> None:
        if self.enabled:
            with open(self.path, "a", newline="") as f:
                csv.writer(f).writerow([step, epoch, repr(float(loss)), repr(float(lr))])


def read_steps(out_dir: str | Path) -> dict[int, float]:
    with open(Path(out_dir) / "steps.csv", newline="") as f:
        return {int(r["step"]): float(r["loss"]) for r in csv.DictReader(f)}


def try_resume(out_dir: Path, model, opt, sched, scaler, device) -> dict | None:
    """Load OUT_DIR/last.pt into the given objects; return it (None when there is none)."""
    path = Path(out_dir) / "last.pt"
    if not path.is_file():
        return None
    st = load_checkpoint(path, map_location=device)
    from .runtime import unwrap

    unwrap(model).load_state_dict(st["model"])
    if "optimizer" in st:
        opt.load_state_dict(st["optimizer"])
    if "scheduler" in st and sched is not None:
        sched.load_state_dict(st["scheduler"])
    if "scaler" in st and scaler is not None and scaler.is_enabled():
        scaler.load_state_dict(st["scaler"])
    set_rng_state(st["rng"])
    return st


def init_from_checkpoint(path: str | Path, model, net: str) -> None:
    """Start training from another run's weights (fine-tuning), not its optimiser or step.

    The checkpoint must be of the same network with the same architecture; a mismatch is
    an InputError (one line) rather than a silent partial load. ``--resume`` takes
    precedence: a resumed run already holds the fine-tuned weights.
    """
    from autorig.errors import InputError

    from .runtime import unwrap

    st = load_checkpoint(path)
    if st.get("net") != net:
        raise InputError(f"train.init_from: {path} is a {st.get('net')!r} checkpoint, not {net!r}")
    try:
        unwrap(model).load_state_dict(st["model"])
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"train.init_from: {path} does not fit this model ({first})") from None


def train_roots(dc: dict) -> list[str]:
    """The dataset folders a trainer reads its training split from: ``data.root``, then each of
    ``data.extra_train_roots`` (more training samples built by another data config, e.g.
    ``configs/data/cpu_real_extra.yaml``; their validation and test splits are never read)."""
    return [dc["root"], *[str(r) for r in (dc.get("extra_train_roots") or [])]]


def train_shards(dc: dict) -> list:
    """Every training shard of :func:`train_roots`, root by root, cut to ``data.max_shards``."""
    from .datasets import list_shards

    shards = [s for r in train_roots(dc) for s in list_shards(r, dc["train_split"])]
    return shards[: dc.get("max_shards")]


def resume_warnings(st: dict, n_train: int, data_root) -> list[str]:
    """Reasons a resumed run will not continue the saved one exactly (printed, not fatal)."""
    from .checkpoint import manifest_hash

    out = []
    saved_n = st.get("n_train")
    if saved_n is not None and int(saved_n) != int(n_train):
        out.append(f"the training set has {n_train} samples, the checkpoint was trained on {saved_n}: "
                   "epoch boundaries and the LR schedule shift")
    h = manifest_hash(data_root)
    if st.get("data_manifest_hash") not in (None, h):
        out.append(f"data manifest hash {h} differs from the checkpoint's {st['data_manifest_hash']}")
    return out


def save_last_and_best(out_dir: Path, *, net, model, opt, sched, scaler, step, epoch, epoch_step, cfg,
                       metric: float | None, best: float | None, metrics: dict, data_root: str,
                       n_train: int | None = None) -> float | None:
    """Write last.pt; copy it to best.pt when ``metric`` improves on ``best`` (lower is better).
    Returns the new best."""
    new_best = best
    if metric is not None and (best is None or metric < best):
        new_best = float(metric)
    state = make_state(net=net, model=model, optimizer=opt, scheduler=sched, scaler=scaler, step=step, epoch=epoch,
                       epoch_step=epoch_step, config=cfg, best_metric=new_best, metrics=metrics, data_root=data_root)
    if n_train is not None:
        state["n_train"] = int(n_train)
    save_checkpoint(Path(out_dir) / "last.pt", state)
    if metric is not None and new_best == float(metric) and (best is None or metric < best):
        save_checkpoint(Path(out_dir) / "best.pt", state)
    return new_best


#: The source kinds every validation reports as its own rows (``val/<kind>/<metric>``), always
#: both, NaN when the split has none, so the CSV header and the summed keys are fixed.
REPORT_KINDS = ("anny", "real")


def kind_masks(kinds) -> dict[str, "np.ndarray"]:
    """Per reported kind, a (B,) bool mask over a batch's ``kind`` codes (autorig.train.datasets.KIND_NAMES)."""
    import numpy as np

    from .datasets import KIND_NAMES

    k = np.asarray(kinds.cpu() if hasattr(kinds, "cpu") else kinds).reshape(-1)
    return {name: k == KIND_NAMES.index(name) for name in REPORT_KINDS}


def kind_rows(sums: dict, prefix: str, metrics: dict[str, str]) -> dict[str, float]:
    """``{prefix}/{kind}/{metric}`` = sums[f"{kind}/{key}"] / sums[f"{kind}/n"] for every kind,
    plus ``{prefix}/kind_mean/{metric}``, the mean over the kinds present (so a small real
    set weighs as much as the anny bodies when a run selects on it)."""
    out: dict[str, float] = {}
    for m, key in metrics.items():
        vals = []
        for kind in REPORT_KINDS:
            n = sums.get(f"{kind}/n", 0.0)
            v = sums[f"{kind}/{key}"] / n if n > 0 else float("nan")
            out[f"{prefix}/{kind}/{m}"] = v
            if n > 0:
                vals.append(v)
        out[f"{prefix}/kind_mean/{m}"] = sum(vals) / len(vals) if vals else float("nan")
    return out


def spread_subset(kinds_of_items, n: int) -> list[int]:
    """At most ``n`` item indices, evenly spaced within each source kind and shared equally
    between the kinds present (a kind with fewer items gives the rest to the others), in
    ascending order. Validation on the first N items would see only the shards that sort
    first (``anny_*`` before ``rig_*``).

    Args:
        kinds_of_items: (N_items,) a kind code per item.
    """
    import numpy as np

    k = np.asarray(kinds_of_items).reshape(-1)
    if n >= len(k):
        return list(range(len(k)))
    groups = [np.nonzero(k == c)[0] for c in np.unique(k)]
    groups.sort(key=len)
    out: list[int] = []
    left = int(n)
    for i, g in enumerate(groups):
        take = min(len(g), left // (len(groups) - i))
        out += [int(g[j]) for j in np.unique(np.linspace(0, len(g) - 1, take).round().astype(int))] if take else []
        left -= take
    return sorted(out)
