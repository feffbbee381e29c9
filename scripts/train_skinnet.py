#!/usr/bin/env python
"""Train SkinNet: EdgeConv over the mesh (+ bone distances) -> per-vertex skin weights.

    python scripts/train_skinnet.py --config configs/skinnet.yaml [--resume] [key=value ...]
    python -m torch.distributed.run --nproc_per_node 2 scripts/train_skinnet.py --config configs/skinnet.yaml

Config -> data -> model -> optimizer -> loop (tqdm) -> validate per epoch -> CSV -> last/best checkpoints.
Validation (on the filtered weights: at most 3 influences above 0.2, renormalised): L1 per vertex, and
RigNet's precision / recall of the per-vertex influence sets (weight > 1e-4); with
``augment.val_perturb_std > 0`` also on bone distances recomputed from perturbed joints, and with
``augment.val_predicted_features`` also on JointNet's own joints and the bone distances from them
(``valpf_*``; ``augment.predicted_features`` trains on those of the training split, see
scripts/predicted_features.py). A joint a rule
placed (shard ``joint_placed``, e.g. a toe the asset lacks) is merged into its parent in the loss and the
metrics (``soft_cross_entropy(joint_mask=...)``); ``val/anny/*`` and ``val/real/*`` report the anny bodies
and the real characters apart, ``val/kind_mean/*`` their mean.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from autorig.geometry.kinematics import filter_weights  # noqa: E402
from autorig.models.skinnet import (build_skinnet, collate_graphs, merge_placed_weights, skin_metrics,  # noqa: E402
                                    soft_cross_entropy)
from autorig.train import common  # noqa: E402
from autorig.train.datasets import SkinNetDataset, list_shards  # noqa: E402
from autorig.train.logger import MetricLogger  # noqa: E402
from autorig.train.runtime import (all_reduce_sums, autocast, cleanup_runtime, grad_scaler, seed_everything,  # noqa: E402
                                   setup_runtime, wrap_ddp)


@torch.no_grad()
def validate(model, loader, rt, fc: dict, prefix: str = "val") -> dict:
    model.eval()
    sums = {"l1_sum": 0.0, "precision_sum": 0.0, "recall_sum": 0.0, "count": 0.0, "ce_sum": 0.0, "meshes": 0.0}
    for kind in common.REPORT_KINDS:
        sums.update({f"{kind}/n": 0.0, f"{kind}/l1_sum": 0.0, f"{kind}/precision_sum": 0.0,
                     f"{kind}/recall_sum": 0.0})
    for batch in loader:
        g = batch["graph"].to(rt.device)
        gt = batch["v_weights"].to(rt.device)
        vmask = batch["joint_mask"].to(rt.device)[g.batch]
        logp = model(g).float()
        sums["ce_sum"] += float(soft_cross_entropy(logp, gt, g.batch, g.num_graphs, joint_mask=vmask)) * g.num_graphs
        sums["meshes"] += g.num_graphs
        w = filter_weights(logp.exp(), k=fc["k"], threshold=fc["threshold"])
        # placed joints scored as part of their parent (their GT weight is a rule's split of it)
        w, gt = merge_placed_weights(w, vmask), merge_placed_weights(gt, vmask)
        for k, v in skin_metrics(w, gt, fc["influence_threshold"]).items():
            sums[k] += v
        vb = g.batch.cpu().numpy()
        for kind, sel in common.kind_masks(batch["kind"]).items():
            vsel = torch.from_numpy(sel[vb]).to(w.device)
            if bool(vsel.any()):
                for k, v in skin_metrics(w[vsel], gt[vsel], fc["influence_threshold"]).items():
                    sums[f"{kind}/n" if k == "count" else f"{kind}/{k}"] += v
    s = all_reduce_sums(sums, rt)
    n = max(s["count"], 1.0)
    out = {f"{prefix}_loss": s["ce_sum"] / max(s["meshes"], 1.0), f"{prefix}_l1": s["l1_sum"] / n,
           f"{prefix}_precision": s["precision_sum"] / n, f"{prefix}_recall": s["recall_sum"] / n}
    out.update(common.kind_rows(s, prefix, {"l1": "l1_sum", "precision": "precision_sum", "recall": "recall_sum"}))
    return out


def main(argv=None) -> int:
    # ------------------------------------------------------------------ config
    cfg, args = common.parse_args(argv, "Train SkinNet")
    rt = setup_runtime(cfg["device"])
    if cfg.get("threads"):
        torch.set_num_threads(int(cfg["threads"]))
    seed_everything(int(cfg["seed"]) + rt.rank)
    dc, ac, tc, mc = cfg["data"], cfg["augment"], cfg["train"], cfg["model"]
    out_dir = Path(cfg["out_dir"])
    # the checkpoint's config then says which predictions (file, SHA-256, data hash) made the
    # features, not only the folder they were in
    for key in ("predicted_features", "val_predicted_features"):
        if ac.get(key) and (Path(ac[key]) / "provenance.json").is_file():
            ac[f"{key}_provenance"] = json.loads((Path(ac[key]) / "provenance.json").read_text())

    # ------------------------------------------------------------------ data
    train_shards = common.train_shards(dc)
    val_shards = list_shards(dc["root"], dc["val_split"])[: dc.get("max_shards")]
    common_kw = dict(knn=mc["knn"], tau=mc["tau"], seed=cfg["seed"], max_poses=dc.get("max_poses"))
    # augment.predicted_features were made on data.root's training split: the extra roots' shards
    # (other poses of the same characters, under the same names) train on the true joints' features only
    train_ds = SkinNetDataset(train_shards, augment=ac["enabled"], flip_prob=ac["flip_prob"], yaw=ac["yaw"],
                              perturb_prob=ac["perturb_prob"], perturb_std=ac["perturb_std"],
                              predicted_features=ac.get("predicted_features"),
                              prediction_prob=float(ac.get("prediction_prob", 0.5)),
                              predicted_shards=list_shards(dc["root"], dc["train_split"]), **common_kw)
    val_ds = SkinNetDataset(val_shards, augment=False, **common_kw)
    val_sets = [("val", val_ds)]
    if float(ac.get("val_perturb_std", 0.0)) > 0:
        val_sets.append(("valpj", SkinNetDataset(val_shards, augment=False, perturb_prob=1.0,
                                                 perturb_std=ac["val_perturb_std"], **common_kw)))
    if ac.get("val_predicted_features"):
        val_sets.append(("valpf", SkinNetDataset(val_shards, augment=False, prediction_prob=1.0,
                                                 predicted_features=ac["val_predicted_features"], **common_kw)))
    bs = int(tc["batch_size"])
    train_loader, train_sampler = common.make_loader(train_ds, bs, rt, shuffle=True, seed=cfg["seed"],
                                                     collate_fn=collate_graphs, num_workers=dc["num_workers"])
    val_loaders = [(name, common.make_loader(ds, bs, rt, shuffle=False, seed=cfg["seed"],
                                             collate_fn=collate_graphs)[0]) for name, ds in val_sets]
    spe = common.steps_per_epoch(len(train_ds), bs, rt)

    # ------------------------------------------------------------------ model, optimizer
    model = build_skinnet(mc).to(rt.device)
    model = wrap_ddp(model, rt, sync_bn=tc.get("sync_bn", False))
    opt = common.make_optimizer(model, tc)
    sched = common.make_scheduler(opt, tc, total_steps=spe * int(tc["epochs"]))
    scaler = grad_scaler(rt, tc["amp"])
    if rt.is_main:
        n_par = sum(p.numel() for p in model.parameters())
        print(f"skinnet: {n_par:,} parameters | {len(train_ds)} train / {len(val_ds)} val poses | "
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
        common.init_from_checkpoint(tc["init_from"], model, "skinnet")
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
            g = batch["graph"].to(rt.device)
            gt = batch["v_weights"].to(rt.device)
            with autocast(rt, tc["amp"]):
                logp = model(g)
            loss = soft_cross_entropy(logp.float(), gt, g.batch, g.num_graphs,
                                      joint_mask=batch["joint_mask"].to(rt.device)[g.batch])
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
            loss_sum += loss.item() * g.num_graphs
            n_seen += g.num_graphs
            steplog.log(step, epoch, loss.item(), opt.param_groups[0]["lr"])
            bar.set_postfix(loss=f"{loss.item():.4f}")
            if max_steps is not None and step >= int(max_steps):
                stop = True
                break
            if val_every and step % val_every == 0:
                break
        epoch_done = epoch_step >= spe or n_seen == 0
        # ---------------------------------------------------------- validate, log, checkpoint
        val: dict = {}
        for name, loader in val_loaders:
            val.update(validate(model, loader, rt, cfg["filter"], prefix=name))
        row = {"epoch": epoch, "step": step, "train_loss": loss_sum / max(n_seen, 1),
               "lr": opt.param_groups[0]["lr"], "time_s": time.time() - t0, "cpu_s": time.process_time() - c0, **val}
        if rt.is_main:
            logger.log(row, step)
            print(f"epoch {epoch} step {step}: train {row['train_loss']:.4f} | val L1 {val['val_l1']:.4f} "
                  f"(anny {val['val/anny/l1']:.4f}, real {val['val/real/l1']:.4f}) "
                  f"P {val['val_precision']:.3f} R {val['val_recall']:.3f}")
            best = common.save_last_and_best(
                out_dir, net="skinnet", model=model, opt=opt, sched=sched, scaler=scaler, step=step,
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
