#!/usr/bin/env python
"""Train FrontNet: decoded joints + SDF patches -> is the labels' front the body's front
(autorig/models/frontnet.py).

    python scripts/train_frontnet.py --config configs/frontnet.yaml [--resume] [key=value ...]

Config -> data -> model -> optimizer -> loop (tqdm) -> validate per epoch -> CSV -> last/best checkpoints.
The inputs are JointNet's own decoded joints (``augment.predictions``, ``data.val_predictions``: the
files ``scripts/predict_joints.py`` writes with the weights FrontNet will judge) or the true joints with
noise, their side labels swapped in place half of the time; the target is whether the labels face the
way the true skeleton faces, the loss binary cross-entropy. Validation, on the validation characters'
predictions, asks what the pipeline asks: each prediction against its own swap, and the one FrontNet
scores higher is kept. ``wrong_side`` is the share of poses whose kept labels face the wrong way
(``wrong_side_in``: the predictions' own share), for anny bodies and real characters apart
(``val/anny/*``, ``val/real/*``) and their mean (``val/kind_mean/*``), with ``bce`` and ``accuracy`` of
the logit's sign on the predictions as they are.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from tqdm import tqdm  # noqa: E402

from autorig.models.frontnet import build_frontnet, swap_sides  # noqa: E402
from autorig.train import common  # noqa: E402
from autorig.train.datasets import FrontNetDataset, collate_dense, list_shards  # noqa: E402
from autorig.train.logger import MetricLogger  # noqa: E402
from autorig.train.runtime import (all_reduce_sums, autocast, cleanup_runtime, grad_scaler, seed_everything,  # noqa: E402
                                   setup_runtime, wrap_ddp)


def to_dev(batch: dict, device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


@torch.no_grad()
def validate(model, loader, rt) -> dict:
    """Each prediction against its swap: the wrong-side share of the kept labels and of the
    predictions' own, BCE and sign accuracy on the predictions, over all poses and per kind."""
    model.eval()  # BatchNorm uses running statistics
    keys = ("n", "wrong", "wrong_in", "bce", "correct")
    sums = {k: 0.0 for k in keys}
    for kind in common.REPORT_KINDS:
        for k in keys:
            sums[f"{kind}/{k}"] = 0.0
    for batch in loader:
        b = to_dev(batch, rt.device)
        args = (b["values"], b["origin"], b["voxel_size"])
        logit = model(*args, b["joints_in"]).float()
        logit_swap = model(*args, swap_sides(b["joints_in"])).float()
        front = b["front"]
        # the swap faces the other way: keep it where it scores higher
        kept_front = torch.where(logit_swap > logit, 1.0 - front, front)
        per = {"n": torch.ones_like(front), "wrong": 1.0 - kept_front, "wrong_in": 1.0 - front,
               "bce": F.binary_cross_entropy_with_logits(logit, front, reduction="none"),
               "correct": ((logit > 0).float() == front).float()}
        per = {k: v.cpu().numpy() for k, v in per.items()}
        for k in keys:
            sums[k] += float(per[k].sum())
        for kind, sel in common.kind_masks(batch["kind"]).items():
            for k in keys:
                sums[f"{kind}/{k}"] += float(per[k][sel].sum())
    sums = all_reduce_sums(sums, rt)
    n = max(sums["n"], 1.0)
    out = {"val_wrong_side": sums["wrong"] / n, "val_wrong_side_in": sums["wrong_in"] / n, "val_bce": sums["bce"] / n}
    out.update(common.kind_rows(sums, "val", {"wrong_side": "wrong", "wrong_side_in": "wrong_in", "bce": "bce",
                                              "accuracy": "correct"}))
    return out


def main(argv=None) -> int:
    # ------------------------------------------------------------------ config
    cfg, args = common.parse_args(argv, "Train FrontNet")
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
    train_ds = FrontNetDataset(train_shards, seed=cfg["seed"], augment=ac["enabled"], predictions=preds,
                               predicted_shards=predicted_shards, swap_prob=ac["swap_prob"],
                               prediction_prob=ac["prediction_prob"], noise_std=ac["noise_std"],
                               jitter_std=ac["jitter_std"], flip_prob=ac["flip_prob"], clip_voxels=clip,
                               max_poses=dc.get("max_poses"))
    val_ds = FrontNetDataset(val_shards, seed=cfg["seed"], augment=False, predictions=dc["val_predictions"],
                             clip_voxels=clip, max_poses=dc.get("max_poses"))
    bs = int(tc["batch_size"])
    # drop_last: a batch of 1 would break BatchNorm in train mode
    train_loader, train_sampler = common.make_loader(train_ds, bs, rt, shuffle=True, seed=cfg["seed"],
                                                     collate_fn=collate_dense, num_workers=dc["num_workers"],
                                                     drop_last=len(train_ds) // rt.world_size > bs)
    val_loader, _ = common.make_loader(val_ds, bs, rt, shuffle=False, seed=cfg["seed"], collate_fn=collate_dense)
    spe = common.steps_per_epoch(len(train_ds), bs, rt, drop_last=train_loader.drop_last)

    # ------------------------------------------------------------------ model, optimizer
    model = build_frontnet(cfg["model"]).to(rt.device)
    model = wrap_ddp(model, rt, sync_bn=tc.get("sync_bn", True))
    opt = common.make_optimizer(model, tc)
    sched = common.make_scheduler(opt, tc, total_steps=spe * int(tc["epochs"]))
    scaler = grad_scaler(rt, tc["amp"])
    if rt.is_main:
        n_par = sum(p.numel() for p in model.parameters())
        n_pred = sum(p is not None for p in train_ds.pred)
        print(f"frontnet: {n_par:,} parameters | {len(train_ds)} train poses ({n_pred} of {len(train_ds.pred)} "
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
        common.init_from_checkpoint(tc["init_from"], model, "frontnet")
        if rt.is_main:
            print(f"initialised from {tc['init_from']}")
    logger = MetricLogger(out_dir, enabled=rt.is_main, tensorboard=tc.get("tensorboard", True), resume=args.resume)
    steplog = common.StepLog(out_dir, rt.is_main, args.resume)
    max_steps = tc.get("max_steps")
    if step == 0 and rt.is_main:   # the predictions' own wrong sides, what FrontNet is to lower
        val = validate(model, val_loader, rt)
        print(f"decoded joints: wrong side {val['val/kind_mean/wrong_side_in']:.3f} (anny "
              f"{val['val/anny/wrong_side_in']:.3f}, real {val['val/real/wrong_side_in']:.3f})")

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
                logit = model(b["values"], b["origin"], b["voxel_size"], b["joints_in"])
            loss = F.binary_cross_entropy_with_logits(logit.float(), b["front"])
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
            loss_sum += loss.item() * len(b["front"])
            n_seen += len(b["front"])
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
            print(f"epoch {epoch} step {step}: train {row['train_loss']:.4f} | val wrong side "
                  f"{val['val/kind_mean/wrong_side']:.3f} (anny {val['val/anny/wrong_side']:.3f}, "
                  f"real {val['val/real/wrong_side']:.3f}; decoded {val['val/kind_mean/wrong_side_in']:.3f}) | "
                  f"bce {val['val/kind_mean/bce']:.3f}")
            best = common.save_last_and_best(
                out_dir, net="frontnet", model=model, opt=opt, sched=sched, scaler=scaler, step=step,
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
