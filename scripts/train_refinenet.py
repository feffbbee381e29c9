#!/usr/bin/env python
"""Train RefineNet: decoded joints + SDF patches -> refined joints (autorig/models/refinenet.py).

    python scripts/train_refinenet.py --config configs/refinenet.yaml [--resume] [key=value ...]

Config -> data -> model -> optimizer -> loop (tqdm) -> validate per epoch -> CSV -> last/best checkpoints.
The inputs are JointNet's own decoded joints (``augment.predictions``, ``data.val_predictions``: the
files ``scripts/predict_joints.py`` writes with the weights RefineNet will refine), the target the
true joints; the loss is the mean joint distance over the character's height (MPJPE), plus
``loss.pair_weight`` times the error of the distances within the close pairs. Validation,
on the validation characters' predictions: MPJPE and the share of collapsed pairs (clavicles, hips,
feet, hands closer than half their true distance) before and after the refinement, for anny bodies and
real characters apart (``val/anny/*``, ``val/real/*``) and their mean (``val/kind_mean/*``). Joints a
rule placed (shard ``joint_placed``) are left out of the loss and the metrics.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from autorig.evaluate.metrics import COLLAPSE_PAIRS  # noqa: E402
from autorig.models.refinenet import build_refinenet  # noqa: E402
from autorig.train import common  # noqa: E402
from autorig.train.datasets import RefineNetDataset, collate_dense, list_shards  # noqa: E402
from autorig.train.logger import MetricLogger  # noqa: E402
from autorig.train.runtime import (all_reduce_sums, autocast, cleanup_runtime, grad_scaler, seed_everything,  # noqa: E402
                                   setup_runtime, wrap_ddp)


def to_dev(batch: dict, device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def joint_error(pred, gt, height, mask):
    """(B, J, 3) joints -> (B,) mean distance over the kept joints, in heights."""
    d = (pred - gt).norm(dim=-1) / height[:, None]
    m = mask.to(d.dtype)
    return (d * m).sum(-1) / m.sum(-1).clamp(min=1.0)


def pair_error(pred, gt, height, mask):
    """(B, J, 3) joints -> (B,) mean error of the distances between the two joints of each collapse pair
    (clavicles, hips, feet, hands), in heights: what MPJPE barely sees when a pair closes up on its midpoint."""
    errs, n = torch.zeros(pred.shape[0], dtype=pred.dtype, device=pred.device), 0
    for a, b in COLLAPSE_PAIRS:
        m = ((mask[:, a] > 0) & (mask[:, b] > 0)).to(pred.dtype)
        errs = errs + m * ((pred[:, a] - pred[:, b]).norm(dim=-1) - (gt[:, a] - gt[:, b]).norm(dim=-1)).abs()
        n += 1
    return errs / n / height


def collapsed(pred, gt, mask, ratio: float = 0.5):
    """(B, J, 3) -> (B,) collapsed pairs, (B,) scored pairs (autorig.evaluate.metrics.collapsed_pairs)."""
    n_col = torch.zeros(pred.shape[0], dtype=pred.dtype, device=pred.device)
    n_pair = torch.zeros_like(n_col)
    for a, b in COLLAPSE_PAIRS:
        true = (gt[:, a] - gt[:, b]).norm(dim=-1)
        scored = (mask[:, a] > 0) & (mask[:, b] > 0) & (true > 0)
        n_pair += scored.to(pred.dtype)
        n_col += (scored & ((pred[:, a] - pred[:, b]).norm(dim=-1) < ratio * true)).to(pred.dtype)
    return n_col, n_pair


@torch.no_grad()
def validate(model, loader, rt) -> dict:
    """MPJPE (heights) and collapsed pairs (per scored pair), decoded (``_in``) and refined: over all
    poses (``val_*``) and per source kind."""
    model.eval()  # BatchNorm uses running statistics
    sums = {k: 0.0 for k in ("n", "mpjpe", "mpjpe_in", "col", "col_in", "pairs")}
    for kind in common.REPORT_KINDS:
        for k in ("n", "mpjpe", "mpjpe_in", "col", "col_in", "pairs"):
            sums[f"{kind}/{k}"] = 0.0
    for batch in loader:
        b = to_dev(batch, rt.device)
        out = model(b["values"], b["origin"], b["voxel_size"], b["joints_in"])
        err = joint_error(out, b["joints"], b["height"], b["joint_mask"]).cpu().numpy()
        err_in = joint_error(b["joints_in"], b["joints"], b["height"], b["joint_mask"]).cpu().numpy()
        col, pairs = (t.cpu().numpy() for t in collapsed(out, b["joints"], b["joint_mask"]))
        col_in, _ = (t.cpu().numpy() for t in collapsed(b["joints_in"], b["joints"], b["joint_mask"]))
        for k, v in (("n", len(err)), ("mpjpe", err.sum()), ("mpjpe_in", err_in.sum()), ("col", col.sum()),
                     ("col_in", col_in.sum()), ("pairs", pairs.sum())):
            sums[k] += float(v)
        for kind, sel in common.kind_masks(batch["kind"]).items():
            sums[f"{kind}/n"] += float(sel.sum())
            sums[f"{kind}/mpjpe"] += float(err[sel].sum())
            sums[f"{kind}/mpjpe_in"] += float(err_in[sel].sum())
            sums[f"{kind}/col"] += float(col[sel].sum())
            sums[f"{kind}/col_in"] += float(col_in[sel].sum())
            sums[f"{kind}/pairs"] += float(pairs[sel].sum())
    sums = all_reduce_sums(sums, rt)
    for kind in common.REPORT_KINDS:   # collapsed pairs per scored pair, as a per-sample mean would not be
        n, p = sums[f"{kind}/n"], max(sums[f"{kind}/pairs"], 1.0)
        sums[f"{kind}/collapsed"] = sums[f"{kind}/col"] / p * n
        sums[f"{kind}/collapsed_in"] = sums[f"{kind}/col_in"] / p * n
    n, p = max(sums["n"], 1.0), max(sums["pairs"], 1.0)
    out = {"val_mpjpe": sums["mpjpe"] / n, "val_mpjpe_in": sums["mpjpe_in"] / n,
           "val_collapsed": sums["col"] / p, "val_collapsed_in": sums["col_in"] / p}
    out.update(common.kind_rows(sums, "val", {"mpjpe": "mpjpe", "mpjpe_in": "mpjpe_in", "collapsed": "collapsed",
                                              "collapsed_in": "collapsed_in"}))
    return out


def main(argv=None) -> int:
    # ------------------------------------------------------------------ config
    cfg, args = common.parse_args(argv, "Train RefineNet")
    rt = setup_runtime(cfg["device"])
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg["threads"]))
    seed_everything(int(cfg["seed"]) + rt.rank)
    dc, ac, tc = cfg["data"], cfg["augment"], cfg["train"]
    out_dir = Path(cfg["out_dir"])
    if not dc.get("val_predictions"):
        from autorig.errors import InputError

        raise InputError("data.val_predictions is required (scripts/predict_joints.py on the validation split)")

    # ------------------------------------------------------------------ data
    train_shards = common.train_shards(dc)
    val_shards = list_shards(dc.get("val_root") or dc["root"], dc["val_split"])[: dc.get("max_shards")]
    # the roots whose training splits the predictions were made on (their shards take them)
    predicted_roots = ac.get("predicted_roots") or [dc["root"]]
    clip = float(cfg["model"].get("clip_voxels", 8.0))
    predicted_shards = [list_shards(r, dc["train_split"]) for r in predicted_roots]
    preds = ac.get("predictions")
    if not isinstance(preds, (list, tuple)) or len(preds) != len(predicted_roots):
        # one file for all the roots, or a list not matched to them: the files' characters are merged
        predicted_shards = [p for shards in predicted_shards for p in shards]
    train_ds = RefineNetDataset(train_shards, seed=cfg["seed"], augment=ac["enabled"], predictions=preds,
                                predicted_shards=predicted_shards,
                                prediction_prob=ac["prediction_prob"], noise_std=ac["noise_std"],
                                jitter_std=ac["jitter_std"], flip_prob=ac["flip_prob"], clip_voxels=clip,
                                max_poses=dc.get("max_poses"))
    val_ds = RefineNetDataset(val_shards, seed=cfg["seed"], augment=False, predictions=dc["val_predictions"],
                              clip_voxels=clip, max_poses=dc.get("max_poses"))
    bs = int(tc["batch_size"])
    # drop_last: a batch of 1 would break BatchNorm in train mode
    train_loader, train_sampler = common.make_loader(train_ds, bs, rt, shuffle=True, seed=cfg["seed"],
                                                     collate_fn=collate_dense, num_workers=dc["num_workers"],
                                                     drop_last=len(train_ds) // rt.world_size > bs)
    val_loader, _ = common.make_loader(val_ds, bs, rt, shuffle=False, seed=cfg["seed"], collate_fn=collate_dense)
    spe = common.steps_per_epoch(len(train_ds), bs, rt, drop_last=train_loader.drop_last)

    # ------------------------------------------------------------------ model, optimizer
    model = build_refinenet(cfg["model"]).to(rt.device)
    model = wrap_ddp(model, rt, sync_bn=tc.get("sync_bn", True))
    opt = common.make_optimizer(model, tc)
    sched = common.make_scheduler(opt, tc, total_steps=spe * int(tc["epochs"]))
    scaler = grad_scaler(rt, tc["amp"])
    if rt.is_main:
        n_par = sum(p.numel() for p in model.parameters())
        n_pred = sum(p is not None for p in train_ds.pred)
        print(f"refinenet: {n_par:,} parameters | {len(train_ds)} train poses ({n_pred} of {len(train_ds.pred)} "
              f"characters with predictions) / {len(val_ds)} val | {spe} steps/epoch | "
              f"device {rt.device} x{rt.world_size}")

    # ------------------------------------------------------------------ resume
    step, start_epoch, epoch_step, best = 0, 0, 0, None
    if args.resume:
        st = common.try_resume(out_dir, model, opt, sched, scaler, rt.device)
        if st is not None:
            step, start_epoch, epoch_step, best = st["step"], st["epoch"], st["epoch_step"], st["best_metric"]
            if rt.is_main:
                print(f"resumed from {out_dir / 'last.pt'} at step {step} (epoch {start_epoch}, +{epoch_step} steps)")
                for w in common.resume_warnings(st, len(train_ds), common.train_roots(dc)):
                    print(f"warning: {w}")
    if step == 0 and tc.get("init_from"):
        common.init_from_checkpoint(tc["init_from"], model, "refinenet")
        if rt.is_main:
            print(f"initialised from {tc['init_from']}")
    logger = MetricLogger(out_dir, enabled=rt.is_main, tensorboard=tc.get("tensorboard", True), resume=args.resume)
    steplog = common.StepLog(out_dir, rt.is_main, args.resume)
    max_steps = tc.get("max_steps")
    if step == 0 and rt.is_main:   # the decoded joints' own figures, the refinement's starting point
        val = validate(model, val_loader, rt)
        print(f"decoded joints: val MPJPE {val['val/kind_mean/mpjpe_in']:.4f} h (anny {val['val/anny/mpjpe_in']:.4f}, "
              f"real {val['val/real/mpjpe_in']:.4f}) | collapsed {val['val/kind_mean/collapsed_in']:.3f}")

    # ------------------------------------------------------------------ loop
    val_every = int(tc.get("val_every_steps") or 0)
    epoch = start_epoch
    while epoch < int(tc["epochs"]):
        train_ds.set_epoch(epoch)
        train_sampler.set_epoch(epoch, start=epoch_step * bs)
        model.train()
        t0, c0, loss_sum, n_seen = time.time(), time.process_time(), 0.0, 0
        bar = tqdm(train_loader, desc=f"epoch {epoch}", disable=not rt.is_main, leave=False)
        stop = False
        for batch in bar:
            b = to_dev(batch, rt.device)
            with autocast(rt, tc["amp"]):
                out = model(b["values"], b["origin"], b["voxel_size"], b["joints_in"])
            loss = joint_error(out.float(), b["joints"], b["height"], b["joint_mask"]).mean()
            if cfg["loss"]["pair_weight"]:
                loss = loss + float(cfg["loss"]["pair_weight"]) * pair_error(
                    out.float(), b["joints"], b["height"], b["joint_mask"]).mean()
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            if tc.get("grad_clip"):
                scaler.unscale_(opt)
                torch.nn.utils.clip_grad_norm_(model.parameters(), float(tc["grad_clip"]))
            scaler.step(opt)
            scaler.update()
            sched.step()
            step += 1
            epoch_step += 1
            loss_sum += loss.item() * len(b["joints"])
            n_seen += len(b["joints"])
            steplog.log(step, epoch, loss.item(), opt.param_groups[0]["lr"])
            bar.set_postfix(loss=f"{loss.item():.4f}")
            if max_steps is not None and step >= int(max_steps):
                stop = True
                break
            if val_every and step % val_every == 0:
                break
        epoch_done = epoch_step >= spe or n_seen == 0
        # ---------------------------------------------------------- validate, log, checkpoint
        val = validate(model, val_loader, rt)
        row = {"epoch": epoch, "step": step, "train_loss": loss_sum / max(n_seen, 1),
               "lr": opt.param_groups[0]["lr"], "time_s": time.time() - t0, "cpu_s": time.process_time() - c0, **val}
        if rt.is_main:
            logger.log(row, step)
            print(f"epoch {epoch} step {step}: train {row['train_loss']:.4f} | val MPJPE "
                  f"{val['val/kind_mean/mpjpe']:.4f} h (anny {val['val/anny/mpjpe']:.4f}, "
                  f"real {val['val/real/mpjpe']:.4f};"
                  f" decoded {val['val/kind_mean/mpjpe_in']:.4f}) | collapsed {val['val/kind_mean/collapsed']:.3f}"
                  f" (decoded {val['val/kind_mean/collapsed_in']:.3f})")
            best = common.save_last_and_best(
                out_dir, net="refinenet", model=model, opt=opt, sched=sched, scaler=scaler, step=step,
                epoch=epoch + 1 if epoch_done else epoch, epoch_step=0 if epoch_done else epoch_step, cfg=cfg,
                metric=val[tc["best_metric"]], best=best, metrics=val, data_root=common.train_roots(dc),
                n_train=len(train_ds))
        if epoch_done:
            epoch, epoch_step = epoch + 1, 0
        if stop:
            break
    logger.close()
    cleanup_runtime(rt)
    return 0


if __name__ == "__main__":
    from autorig.errors import AutorigError

    try:
        sys.exit(main())
    except AutorigError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
