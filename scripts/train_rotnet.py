#!/usr/bin/env python
"""Train RotNet: posed joints -> global joint rotations (6D), MLP with batch norm.

    python scripts/train_rotnet.py --config configs/rotnet.yaml [--resume] [key=value ...]
    python -m torch.distributed.run --nproc_per_node 2 scripts/train_rotnet.py --config configs/rotnet.yaml

Config -> data -> model -> optimizer -> loop (tqdm) -> validate per epoch -> CSV -> last/best checkpoints.
Validation: mean and per-joint geodesic angle error (degrees) and bind-pose MPJPE (character heights),
on the validation characters with a fixed joint-noise level (``augment.val_noise_std``). Joints a rule
placed (shard ``joint_placed``) are left out of the loss and the metrics; ``val/anny/*`` and ``val/real/*``
report the anny bodies and the real characters apart, ``val/kind_mean/*`` their mean.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from autorig.geometry.kinematics import bind_joints_from_pose  # noqa: E402
from autorig.geometry.rotations import geodesic_angle  # noqa: E402
from autorig.models.rotnet import bind_pose_error, build_rotnet, rotnet_loss  # noqa: E402
from autorig.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS  # noqa: E402
from autorig.train import common  # noqa: E402
from autorig.train.datasets import RotNetDataset, collate_dense, list_shards  # noqa: E402
from autorig.train.logger import MetricLogger  # noqa: E402
from autorig.train.runtime import (all_reduce_sums, autocast, cleanup_runtime, grad_scaler, seed_everything,  # noqa: E402
                                   setup_runtime, wrap_ddp)


def to_dev(batch: dict, device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


@torch.no_grad()
def validate(model, loader, rt) -> dict:
    """Mean / per-joint angle error (deg) and bind-pose MPJPE (character heights)."""
    model.eval()  # BatchNorm uses running statistics, dropout off
    sums = {f"ang_{j}": 0.0 for j in range(NUM_JOINTS)}
    sums.update({f"cnt_{j}": 0.0 for j in range(NUM_JOINTS)})
    sums.update(bind_sum=0.0, count=0.0)
    for kind in common.REPORT_KINDS:
        sums.update({f"{kind}/n": 0.0, f"{kind}/angle": 0.0, f"{kind}/bind": 0.0})
    for batch in loader:
        b = to_dev(batch, rt.device)
        pred = model(b["joints_in"])
        ang = torch.rad2deg(geodesic_angle(pred, b["rotations"]))  # (B, 22)
        gt_bind = bind_joints_from_pose(b["joints"], b["rotations"], PARENTS)
        err = bind_pose_error(pred, b["joints_in"], gt_bind, b["height"])  # (B, 22)
        m = b["joint_mask"].to(ang.dtype)
        kept = m.sum(-1).clamp(min=1.0)
        for j in range(NUM_JOINTS):
            sums[f"ang_{j}"] += float((ang[:, j] * m[:, j]).sum())
            sums[f"cnt_{j}"] += float(m[:, j].sum())
        per_bind = ((err * m).sum(-1) / kept).cpu().numpy()
        per_ang = ((ang * m).sum(-1) / kept).cpu().numpy()
        sums["bind_sum"] += float(per_bind.sum())
        sums["count"] += float(ang.shape[0])
        for kind, sel in common.kind_masks(batch["kind"]).items():
            sums[f"{kind}/n"] += float(sel.sum())
            sums[f"{kind}/angle"] += float(per_ang[sel].sum())
            sums[f"{kind}/bind"] += float(per_bind[sel].sum())
    sums = all_reduce_sums(sums, rt)
    n = max(sums["count"], 1.0)
    out = {"val_angle_deg": sum(sums[f"ang_{j}"] for j in range(NUM_JOINTS))
           / max(sum(sums[f"cnt_{j}"] for j in range(NUM_JOINTS)), 1.0),
           "val_bind_mpjpe": sums["bind_sum"] / n}
    out.update(common.kind_rows(sums, "val", {"angle_deg": "angle", "bind_mpjpe": "bind"}))
    out.update({f"val_angle_{JOINT_NAMES[j]}": sums[f"ang_{j}"] / sums[f"cnt_{j}"] if sums[f"cnt_{j}"] > 0
                else float("nan") for j in range(NUM_JOINTS)})
    return out


def main(argv=None) -> int:
    # ------------------------------------------------------------------ config
    cfg, args = common.parse_args(argv, "Train RotNet")
    rt = setup_runtime(cfg["device"])
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg["threads"]))
    seed_everything(int(cfg["seed"]) + rt.rank)
    dc, ac, tc = cfg["data"], cfg["augment"], cfg["train"]
    out_dir = Path(cfg["out_dir"])

    # ------------------------------------------------------------------ data
    train_shards = common.train_shards(dc)
    val_shards = list_shards(dc["root"], dc["val_split"])[: dc.get("max_shards")]
    # augment.predictions were made on data.root's training split: the extra roots' shards (other poses
    # of the same characters, under the same names) train on noise only
    train_ds = RotNetDataset(train_shards, seed=cfg["seed"], augment=ac["enabled"], noise_std=ac["noise_std"],
                             flip_prob=ac["flip_prob"], yaw=ac["yaw"], predictions=ac.get("predictions"),
                             prediction_prob=ac.get("prediction_prob", 0.5), max_poses=dc.get("max_poses"),
                             predicted_shards=list_shards(dc["root"], dc["train_split"]))
    val_ds = RotNetDataset(val_shards, seed=cfg["seed"], augment=False, noise_std=ac["val_noise_std"],
                           max_poses=dc.get("max_poses"))
    bs = int(tc["batch_size"])
    # drop_last: a batch of 1 would break BatchNorm in train mode
    train_loader, train_sampler = common.make_loader(train_ds, bs, rt, shuffle=True, seed=cfg["seed"],
                                                     collate_fn=collate_dense, num_workers=dc["num_workers"],
                                                     drop_last=len(train_ds) // rt.world_size > bs)
    val_loader, _ = common.make_loader(val_ds, bs, rt, shuffle=False, seed=cfg["seed"], collate_fn=collate_dense)
    spe = common.steps_per_epoch(len(train_ds), bs, rt, drop_last=train_loader.drop_last)

    # ------------------------------------------------------------------ model, optimizer
    model = build_rotnet(cfg["model"]).to(rt.device)
    model = wrap_ddp(model, rt, sync_bn=tc.get("sync_bn", True))
    opt = common.make_optimizer(model, tc)
    sched = common.make_scheduler(opt, tc, total_steps=spe * int(tc["epochs"]))
    scaler = grad_scaler(rt, tc["amp"])
    if rt.is_main:
        n_par = sum(p.numel() for p in model.parameters())
        print(f"rotnet: {n_par:,} parameters | {len(train_ds)} train / {len(val_ds)} val poses | "
              f"{spe} steps/epoch | device {rt.device} x{rt.world_size}")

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
        # fine-tuning: another run's weights, with a fresh optimiser and schedule
        common.init_from_checkpoint(tc["init_from"], model, "rotnet")
        if rt.is_main:
            print(f"initialised from {tc['init_from']}")
    logger = MetricLogger(out_dir, enabled=rt.is_main, tensorboard=tc.get("tensorboard", True), resume=args.resume)
    steplog = common.StepLog(out_dir, rt.is_main, args.resume)
    max_steps = tc.get("max_steps")

    # ------------------------------------------------------------------ loop
    # An epoch may be cut into segments of val_every_steps steps: each segment ends with
    # validation + checkpoints and the next restarts the same epoch's sampler at the next
    # batch (the same mechanism as --resume).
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
                pred = model(b["joints_in"])
            gt_bind = bind_joints_from_pose(b["joints"], b["rotations"], PARENTS)
            loss = rotnet_loss(pred.float(), b["rotations"], b["joints_in"], gt_bind, b["height"],
                               bind_weight=cfg["loss"]["bind_weight"], joint_mask=b["joint_mask"])
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss.total).backward()
            if tc.get("grad_clip"):
                scaler.unscale_(opt)
                torch.nn.utils.clip_grad_norm_(model.parameters(), float(tc["grad_clip"]))
            scaler.step(opt)
            scaler.update()
            sched.step()
            step += 1
            epoch_step += 1
            loss_sum += loss.total.item() * len(b["joints"])
            n_seen += len(b["joints"])
            steplog.log(step, epoch, loss.total.item(), opt.param_groups[0]["lr"])
            bar.set_postfix(loss=f"{loss.total.item():.4f}", deg=f"{math.degrees(loss.geodesic.item()):.1f}")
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
            print(f"epoch {epoch} step {step}: train {row['train_loss']:.4f} | val angle {val['val_angle_deg']:.2f} deg"
                  f" (anny {val['val/anny/angle_deg']:.2f}, real {val['val/real/angle_deg']:.2f})"
                  f" | bind MPJPE {val['val_bind_mpjpe']:.4f} h")
            best = common.save_last_and_best(
                out_dir, net="rotnet", model=model, opt=opt, sched=sched, scaler=scaler, step=step,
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
