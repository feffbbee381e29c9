#!/usr/bin/env python
"""Train JointNet: SDF grid -> 22 joint heatmaps (3D stacked hourglass).

    python scripts/train_jointnet.py --config configs/jointnet.yaml [--resume] [key=value ...]
    python -m torch.distributed.run --nproc_per_node 2 scripts/train_jointnet.py --config configs/jointnet.yaml

Config -> data -> model -> optimizer -> loop (tqdm) -> validate per epoch -> CSV -> last/best checkpoints.
Validation: MPJPE of the decoded joints (decode.method: per-heatmap argmax in the occupied region, or the
skeleton-aware decoder of autorig/models/joint_decode.py; sub-voxel quadratic refinement, mapped to the
network frame through GridSpec) in units of character height (divided by norm_scale). Joints a rule placed
(shard ``joint_placed``) are left out of the loss and the metrics. ``val_mpjpe`` pools all validation poses;
``val/anny/mpjpe`` and ``val/real/mpjpe`` are the anny bodies and the real characters apart, and
``val/kind_mean/mpjpe`` their mean (``train.best_metric`` may name any of them).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from autorig.errors import InputError  # noqa: E402
from autorig.models.joint_decode import decode_joints, prior_from_shards  # noqa: E402
from autorig.models.jointnet import build_jointnet, jointnet_loss  # noqa: E402
from autorig.skeleton import JOINT_NAMES, NUM_JOINTS  # noqa: E402
from autorig.train import common  # noqa: E402
from autorig.train.datasets import JointNetDataset, collate_dense, list_shards  # noqa: E402
from autorig.train.logger import MetricLogger  # noqa: E402
from autorig.train.runtime import (all_reduce_sums, autocast, cleanup_runtime, grad_scaler, seed_everything,  # noqa: E402
                                   setup_runtime, wrap_ddp)


def to_dev(batch: dict, device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


@torch.no_grad()
def predict_joints(logits: torch.Tensor, batch: dict, resolution: int, decode_cfg: dict) -> np.ndarray:
    """(B, 22, 3) decoded joints in the network frame from the last stack's logits."""
    return decode_joints(logits, batch["sdf"], batch["origin"].cpu().numpy(), batch["voxel_size"].cpu().numpy(),
                         resolution, decode_cfg)


@torch.no_grad()
def validate(model, loader, rt, cfg) -> dict:
    model.eval()
    R = int(cfg["model"]["resolution"])
    sums = {f"err_{j}": 0.0 for j in range(NUM_JOINTS)}
    sums.update({f"cnt_{j}": 0.0 for j in range(NUM_JOINTS)})
    sums.update(count=0.0, loss_sum=0.0)
    for kind in common.REPORT_KINDS:
        sums.update({f"{kind}/n": 0.0, f"{kind}/mpjpe": 0.0})
    sigma = float(cfg["model"]["sigma"]) / 2.0
    max_batches = cfg["train"].get("val_max_batches")
    sym = bool(cfg["loss"].get("symmetric_pairs", False))
    for i, batch in enumerate(loader):
        if max_batches is not None and i >= int(max_batches):
            break
        b = to_dev(batch, rt.device)
        outs = model(b["input"])
        sums["loss_sum"] += float(jointnet_loss(outs, b["joints_hm"], sigma, symmetric_pairs=sym,
                                                joint_mask=b["joint_mask"]).bce) * len(b["input"])
        pred = predict_joints(outs[-1], b, R, cfg["decode"])
        err = np.linalg.norm(pred - batch["joints"].numpy(), axis=-1) / batch["height"].numpy()[:, None]
        m = batch["joint_mask"].numpy().astype(np.float64)
        for j in range(NUM_JOINTS):
            sums[f"err_{j}"] += float((err[:, j] * m[:, j]).sum())
            sums[f"cnt_{j}"] += float(m[:, j].sum())
        sums["count"] += float(len(err))
        per_sample = (err * m).sum(1) / np.maximum(m.sum(1), 1.0)
        for kind, sel in common.kind_masks(batch["kind"]).items():
            sums[f"{kind}/n"] += float(sel.sum())
            sums[f"{kind}/mpjpe"] += float(per_sample[sel].sum())
    s = all_reduce_sums(sums, rt)
    n = max(s["count"], 1.0)
    kept = max(sum(s[f"cnt_{j}"] for j in range(NUM_JOINTS)), 1.0)
    out = {"val_bce": s["loss_sum"] / n,
           "val_mpjpe": sum(s[f"err_{j}"] for j in range(NUM_JOINTS)) / kept}
    out.update(common.kind_rows(s, "val", {"mpjpe": "mpjpe"}))
    out.update({f"val_mpjpe_{JOINT_NAMES[j]}": s[f"err_{j}"] / s[f"cnt_{j}"] if s[f"cnt_{j}"] > 0 else float("nan")
                for j in range(NUM_JOINTS)})
    return out


def main(argv=None) -> int:
    # ------------------------------------------------------------------ config
    cfg, args = common.parse_args(argv, "Train JointNet")
    rt = setup_runtime(cfg["device"])
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg["threads"]))
    seed_everything(int(cfg["seed"]) + rt.rank)
    dc, ac, tc, mc, lc = cfg["data"], cfg["augment"], cfg["train"], cfg["model"], cfg["loss"]
    out_dir = Path(cfg["out_dir"])

    # ------------------------------------------------------------------ data
    train_shards = common.train_shards(dc)
    val_shards = list_shards(dc["root"], dc["val_split"])[: dc.get("max_shards")]
    kw = dict(resolution=mc["resolution"], clip_voxels=mc["clip_voxels"], seed=cfg["seed"], max_poses=dc.get("max_poses"))
    if lc.get("symmetric_pairs") and cfg["decode"]["method"] != "skeleton":
        raise InputError("loss.symmetric_pairs needs decode.method=skeleton (argmax cannot name the sides)")
    # The skeleton decoder's bone-length prior is a statistic of the training characters;
    # it goes into the saved config, so every checkpoint decodes the way it was validated.
    cfg["decode"]["prior"] = prior_from_shards(train_shards)
    # decode.canonical: the grids are turned to face +Z and the channels are labelled (the pipeline turns
    # by FacingNet's facing); validation turns by the true facing, so val MPJPE is with the facing known.
    canonical = bool(cfg["decode"].get("canonical", False))
    if canonical and lc.get("symmetric_pairs"):
        raise InputError("decode.canonical trains labelled channels: set loss.symmetric_pairs=false")
    kw["canonical"] = canonical
    train_ds = JointNetDataset(train_shards, augment=ac["enabled"], flip_prob=ac["flip_prob"], yaw90=ac["yaw90"],
                               facing_noise_deg=float(ac.get("facing_noise_deg", 0.0)),
                               shape_prob=float(ac.get("shape_prob", 0.0)), scale_std=float(ac.get("scale_std", 0.1)),
                               offset_voxels=float(ac.get("offset_voxels", 1.0)), **kw)
    val_ds = JointNetDataset(val_shards, augment=False, **kw)
    bs = int(tc["batch_size"])
    train_loader, train_sampler = common.make_loader(train_ds, bs, rt, shuffle=True, seed=cfg["seed"],
                                                     collate_fn=collate_dense, num_workers=dc["num_workers"])
    if tc.get("val_max_batches") is not None:
        # a fixed subset spread over the split and shared between anny and real characters
        n_val = int(tc["val_max_batches"]) * bs * rt.world_size
        val_ds = torch.utils.data.Subset(val_ds, common.spread_subset([val_ds.kinds[s] for s, _ in val_ds.index], n_val))
    val_loader, _ = common.make_loader(val_ds, bs, rt, shuffle=False, seed=cfg["seed"], collate_fn=collate_dense)
    spe = common.steps_per_epoch(len(train_ds), bs, rt)

    # ------------------------------------------------------------------ model, optimizer
    model = build_jointnet(mc).to(rt.device)
    model = wrap_ddp(model, rt, sync_bn=tc.get("sync_bn", False))
    opt = common.make_optimizer(model, tc)
    sched = common.make_scheduler(opt, tc, total_steps=spe * int(tc["epochs"]))
    scaler = grad_scaler(rt, tc["amp"])
    sigma_hm = float(mc["sigma"]) / 2.0  # config sigma is in input voxels; heatmaps are at R/2
    if rt.is_main:
        n_par = sum(p.numel() for p in model.parameters())
        print(f"jointnet: {n_par:,} parameters | {len(train_ds)} train / {len(val_ds)} val poses | "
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
        common.init_from_checkpoint(tc["init_from"], model, "jointnet")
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
                outs = model(b["input"])
            loss = jointnet_loss([o.float() for o in outs], b["joints_hm"], sigma_hm,
                                 integral_weight=lc["integral_weight"], pos_weight=lc["pos_weight"],
                                 symmetric_pairs=bool(lc.get("symmetric_pairs", False)), joint_mask=b["joint_mask"])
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
            loss_sum += loss.total.item() * len(b["input"])
            n_seen += len(b["input"])
            steplog.log(step, epoch, loss.total.item(), opt.param_groups[0]["lr"])
            bar.set_postfix(loss=f"{loss.total.item():.5f}")
            if max_steps is not None and step >= int(max_steps):
                stop = True
                break
            if val_every and step % val_every == 0:
                break
        epoch_done = epoch_step >= spe or n_seen == 0
        # ---------------------------------------------------------- validate, log, checkpoint
        val = validate(model, val_loader, rt, cfg)
        row = {"epoch": epoch, "step": step, "train_loss": loss_sum / max(n_seen, 1),
               "lr": opt.param_groups[0]["lr"], "time_s": time.time() - t0, "cpu_s": time.process_time() - c0, **val}
        if rt.is_main:
            logger.log(row, step)
            print(f"epoch {epoch} step {step}: train {row['train_loss']:.5f} | val MPJPE {val['val_mpjpe']:.4f} h"
                  f" (anny {val['val/anny/mpjpe']:.4f}, real {val['val/real/mpjpe']:.4f})")
            best = common.save_last_and_best(
                out_dir, net="jointnet", model=model, opt=opt, sched=sched, scaler=scaler, step=step,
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
