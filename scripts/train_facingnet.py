#!/usr/bin/env python
"""Train FacingNet: SDF grid -> the body's forward direction (autorig/models/facingnet.py).

    python scripts/train_facingnet.py --config configs/facingnet.yaml [--resume] [key=value ...]

Config -> data -> model -> optimizer -> loop (tqdm) -> validate every ``val_every_steps``
-> CSV -> last/best checkpoints. Inputs and augmentation are JointNet's (the same
dataset class: mirror along x, quarter turns about the vertical); the target is the
ground-truth skeleton's forward direction, computed from the augmented joints, so it
follows every augmentation exactly. Validation, on the validation characters with the
eight-view test-time averaging the decoder uses: ``wrong_side``, the share of poses whose
predicted facing is more than 90 degrees from the truth in the plane perpendicular to
the torso (the sides would be named wrong), and the mean angle there; over the validation
poses (spread equally over the source kinds) and for anny bodies and real characters
apart (``val/anny/*``, ``val/real/*``).
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from autorig.models.facingnet import build_facingnet, facing_agreement, facing_loss, predict_facing  # noqa: E402
from autorig.models.jointnet import facing_target  # noqa: E402
from autorig.skeleton import JOINT_INDEX  # noqa: E402
from autorig.train import common  # noqa: E402
from autorig.train.datasets import JointNetDataset, collate_dense, list_shards  # noqa: E402
from autorig.train.logger import MetricLogger  # noqa: E402
from autorig.train.runtime import (autocast, cleanup_runtime, grad_scaler, seed_everything, setup_runtime,  # noqa: E402
                                   wrap_ddp)

KEYS = ("input", "joints", "kind")


def to_dev(batch: dict, device) -> dict:
    return {k: batch[k].to(device, non_blocking=True) for k in KEYS}


@torch.no_grad()
def validate(model, ds, items, rt, batch_size: int) -> dict:
    """Wrong-side share, share more than 45 deg off (where a labelled-sides JointNet's quarter turn may be
    wrong) and mean facing angle (deg, in the torso's plane) per source kind."""
    model.eval()  # BatchNorm running statistics
    sums = {"n": 0.0, "wrong": 0.0, "angle": 0.0, "off45": 0.0}
    for kind in common.REPORT_KINDS:
        sums.update({f"{kind}/n": 0.0, f"{kind}/wrong": 0.0, f"{kind}/angle": 0.0, f"{kind}/off45": 0.0})
    for i0 in range(0, len(items), batch_size):
        b = to_dev(collate_dense([ds[i] for i in items[i0:i0 + batch_size]]), rt.device)
        pred = predict_facing(model, b["input"], tta=True).double().cpu().numpy()
        J = b["joints"].double()
        target = facing_target(J).cpu().numpy()
        up = (J[:, JOINT_INDEX["Neck"]] - J[:, JOINT_INDEX["Hips"]]).cpu().numpy()
        cos = facing_agreement(pred, target, up)
        sums["n"] += len(cos)
        sums["wrong"] += float((cos <= 0).sum())
        sums["off45"] += float((cos < np.sqrt(0.5)).sum())
        sums["angle"] += float(np.degrees(np.arccos(np.clip(cos, -1, 1))).sum())
        for kind, sel in common.kind_masks(b["kind"]).items():
            sums[f"{kind}/n"] += float(sel.sum())
            sums[f"{kind}/wrong"] += float((cos[sel] <= 0).sum())
            sums[f"{kind}/off45"] += float((cos[sel] < np.sqrt(0.5)).sum())
            sums[f"{kind}/angle"] += float(np.degrees(np.arccos(np.clip(cos[sel], -1, 1))).sum())
    model.train()
    n = max(sums["n"], 1.0)
    return {"val_wrong_side": sums["wrong"] / n, "val_off45": sums["off45"] / n, "val_angle_deg": sums["angle"] / n,
            **common.kind_rows(sums, "val", {"wrong_side": "wrong", "off45": "off45", "angle_deg": "angle"})}


def main(argv=None) -> int:
    # ------------------------------------------------------------------ config
    cfg, args = common.parse_args(argv, "Train FacingNet")
    rt = setup_runtime(cfg["device"])
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg["threads"]))
    seed_everything(int(cfg["seed"]) + rt.rank)
    dc, ac, tc, mc = cfg["data"], cfg["augment"], cfg["train"], cfg["model"]
    out_dir = Path(cfg["out_dir"])

    # ------------------------------------------------------------------ data
    R, clip = int(mc["resolution"]), float(mc.get("clip_voxels", 8.0))
    train_ds = JointNetDataset(common.train_shards(dc), resolution=R,
                               clip_voxels=clip, seed=cfg["seed"], augment=ac["enabled"], flip_prob=ac["flip_prob"],
                               yaw90=ac["yaw90"], max_poses=dc.get("max_poses"),
                               shape_prob=float(ac.get("shape_prob", 0.0)), scale_std=float(ac.get("scale_std", 0.1)),
                               offset_voxels=float(ac.get("offset_voxels", 1.0)))
    val_ds = JointNetDataset(list_shards(dc["root"], dc["val_split"])[: dc.get("max_shards")], resolution=R,
                             clip_voxels=clip, augment=False, max_poses=dc.get("max_poses"))
    # validation spread over the kinds: the first N items would all be anny_* shards
    val_items = common.spread_subset([val_ds.kinds[s] for s, _ in val_ds.index], int(tc.get("val_max_items") or 10**9))
    bs = int(tc["batch_size"])
    train_loader, train_sampler = common.make_loader(train_ds, bs, rt, shuffle=True, seed=cfg["seed"],
                                                     collate_fn=collate_dense, num_workers=dc["num_workers"],
                                                     drop_last=len(train_ds) // rt.world_size > bs)
    spe = common.steps_per_epoch(len(train_ds), bs, rt, drop_last=train_loader.drop_last)

    # ------------------------------------------------------------------ model, optimizer
    model = build_facingnet(mc).to(rt.device)
    model = wrap_ddp(model, rt, sync_bn=tc.get("sync_bn", True))
    opt = common.make_optimizer(model, tc)
    sched = common.make_scheduler(opt, tc, total_steps=spe * int(tc["epochs"]))
    scaler = grad_scaler(rt, tc["amp"])
    if rt.is_main:
        n_par = sum(p.numel() for p in model.parameters())
        print(f"facingnet: {n_par:,} parameters | {len(train_ds)} train / {len(val_items)} val poses | "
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
        common.init_from_checkpoint(tc["init_from"], model, "facingnet")
        if rt.is_main:
            print(f"initialised from {tc['init_from']}")
    logger = MetricLogger(out_dir, enabled=rt.is_main, tensorboard=tc.get("tensorboard", True), resume=args.resume)
    steplog = common.StepLog(out_dir, rt.is_main, args.resume)
    max_steps = tc.get("max_steps")

    # ------------------------------------------------------------------ loop
    # epochs cut into segments of val_every_steps steps, each ending with validation and
    # checkpoints; the next segment restarts the epoch's sampler at the next batch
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
                pred = model(b["input"])
            loss = facing_loss(pred.float(), facing_target(b["joints"].float()))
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
            bar.set_postfix(loss=f"{loss.item():.4f}", deg=f"{math.degrees(math.acos(max(-1.0, 1 - loss.item()))):.0f}")
            if max_steps is not None and step >= int(max_steps):
                stop = True
                break
            if val_every and step % val_every == 0:
                break
        epoch_done = epoch_step >= spe or n_seen == 0
        # ---------------------------------------------------------- validate, log, checkpoint
        val = validate(model, val_ds, val_items, rt, bs)
        row = {"epoch": epoch, "step": step, "train_loss": loss_sum / max(n_seen, 1),
               "lr": opt.param_groups[0]["lr"], "time_s": time.time() - t0, "cpu_s": time.process_time() - c0, **val}
        if rt.is_main:
            logger.log(row, step)
            print(f"epoch {epoch} step {step}: train {row['train_loss']:.4f} | val wrong side "
                  f"anny {val['val/anny/wrong_side']:.3f}, real {val['val/real/wrong_side']:.3f} | angle "
                  f"anny {val['val/anny/angle_deg']:.1f}, real {val['val/real/angle_deg']:.1f} deg", flush=True)
            best = common.save_last_and_best(
                out_dir, net="facingnet", model=model, opt=opt, sched=sched, scaler=scaler, step=step,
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
