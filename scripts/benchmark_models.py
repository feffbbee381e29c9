#!/usr/bin/env python
"""Size and speed of JointNet, RotNet and SkinNet at each config profile (cpu, paper).

    python scripts/benchmark_models.py [--nets jointnet rotnet skinnet] [--profiles cpu paper] [--reps 3]
                                       [--threads N] [--device cpu|cuda]

For each network and profile: parameter count; training forward and backward time per sample
(at the profile's batch size, capped by --max-batch); inference time per sample (eval(), no_grad,
batch 1: the pipeline's setting) on CPU; peak memory. For RotNet also a rig's read as the pipeline
does it: one view, and the 8 symmetry views of the shipped weights, against it in the same run.

Memory method: every (net, profile) runs in a fresh subprocess; peak resident set size
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``) is read after the model and inputs are built
(baseline) and again after the timed runs; the delta is the extra peak the forward/backward passes
needed (activations, gradients, optimizer-free). On CUDA, torch.cuda.max_memory_allocated instead.
Inputs are synthetic with the real shapes: the SDF grid of the profile's resolution; 128 random
skeletons; a closed mesh of ~4K vertices (the cpu dataset's decimation bound) with its real edge
graph and kNN. Timings are medians of --reps runs after one warm-up.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

REPO = Path(__file__).resolve().parents[1]


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _median_time(fn, reps: int, sync) -> float:
    fn()
    sync()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        sync()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _mesh(target_verts: int = 4000):
    import numpy as np
    import trimesh

    # a capsule-like closed surface with ~target_verts vertices
    m = trimesh.creation.icosphere(subdivisions=5)
    m.vertices *= np.array([0.25, 1.0, 0.15])
    from autorig.geometry.mesh_ops import decimate, mesh_edges

    v, f = decimate(np.asarray(m.vertices), np.asarray(m.faces), target_verts)
    return v, f, mesh_edges(f)


def run_one(net: str, profile: str, reps: int, max_batch: int, device: str) -> dict:
    import numpy as np
    import torch

    from autorig.models import build_model
    from autorig.train.config import load_config

    cfg = load_config(REPO / "configs" / f"{net}.yaml", [f"profile={profile}"])
    dev = torch.device(device)
    model = build_model(net, cfg["model"]).to(dev)
    n_params = sum(p.numel() for p in model.parameters())
    bs = min(int(cfg["train"]["batch_size"]), max_batch)
    g = torch.Generator().manual_seed(0)

    if net == "jointnet":
        from autorig.models.jointnet import jointnet_loss

        R = int(cfg["model"]["resolution"])
        x = torch.rand(bs, 1, R, R, R, generator=g).to(dev) * 2 - 1
        hm = (torch.rand(bs, 22, 3, generator=g) * (R // 2 - 1)).to(dev)
        sig = float(cfg["model"]["sigma"]) / 2

        def train_step():
            jointnet_loss(model(x), hm, sig).total.backward()

        def infer():
            model(x[:1])

        shape = f"SDF {R}^3, batch {bs}"
    elif net == "rotnet":
        from autorig.models.rotnet import rotnet_loss

        j = torch.randn(bs, 22, 3, generator=g).to(dev)
        R = torch.linalg.qr(torch.randn(bs, 22, 3, 3, generator=g))[0].to(dev)
        R = R * torch.sign(torch.det(R))[..., None, None]
        h = torch.ones(bs, device=dev)

        def train_step():
            rotnet_loss(model(j), R, j, j, h).total.backward()

        def infer():
            model(j[:1])

        shape = f"22 joints, batch {bs}"
    else:
        from autorig.models.skinnet import collate_graphs, knn_neighbours, mesh_neighbours, soft_cross_entropy, FEATURE_DIM

        v, f, e = _mesh(4000)
        rng = np.random.default_rng(0)
        item = {"x": rng.normal(size=(len(v), FEATURE_DIM)).astype(np.float32),
                "mesh_nbr": mesh_neighbours(e, len(v)), "knn_nbr": knn_neighbours(v, int(cfg["model"]["knn"])),
                "v_weights": rng.dirichlet(np.ones(22), size=len(v)).astype(np.float32)}
        batch = collate_graphs([item] * bs)
        one = collate_graphs([item])["graph"].to(dev)
        gb, wt = batch["graph"].to(dev), batch["v_weights"].to(dev)

        def train_step():
            soft_cross_entropy(model(gb), wt, gb.batch, gb.num_graphs).backward()

        def infer():
            model(one)

        shape = f"mesh {len(v)} verts, batch {bs}"

    sync = (lambda: torch.cuda.synchronize()) if dev.type == "cuda" else (lambda: None)
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    base = _rss_mb()
    model.train()
    t_train = _median_time(train_step, reps, sync)

    # forward alone (train mode, with autograd graph) to split forward / backward
    def fwd_only():
        with torch.enable_grad():
            if net == "jointnet":
                model(x)
            elif net == "rotnet":
                model(j)
            else:
                model(gb)

    t_fwd = _median_time(fwd_only, reps, sync)
    model.eval()
    with torch.no_grad():
        t_inf = _median_time(infer, reps, sync)
    views = {}
    if net == "rotnet":
        # the pipeline's read (autorig.models.rotnet.rotations_over_views): one view against the
        # 8 symmetry views the shipped rotnet.pt asks for, both including the SO(3) projection
        from autorig.models.rotnet import rotations_over_views

        j0 = j[0].double().cpu().numpy()
        for n, m in ((1, False), (4, True)):
            views[f"views_{n * (2 if m else 1)}_ms"] = 1e3 * _median_time(
                lambda: rotations_over_views(model, j0, n, m), reps, sync)
    peak = _rss_mb()
    out = {"net": net, "profile": profile, "params": n_params, "shape": shape, "batch": bs,
           "fwd_ms_per_sample": 1e3 * t_fwd / bs, "bwd_ms_per_sample": 1e3 * max(t_train - t_fwd, 0) / bs,
           "infer_ms_per_sample": 1e3 * t_inf, "rss_base_mb": base, "rss_peak_mb": peak,
           "peak_delta_mb": peak - base, **views}
    if dev.type == "cuda":
        out["cuda_peak_mb"] = torch.cuda.max_memory_allocated() / 2**20
    return out


def machine() -> str:
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{cpu}; {os.cpu_count()} logical CPUs; torch {torch.__version__}, {torch.get_num_threads()} threads; "
            f"load average {load:.1f} at start")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nets", nargs="+", default=["jointnet", "rotnet", "skinnet"])
    ap.add_argument("--profiles", nargs="+", default=["cpu", "paper"])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--max-batch", type=int, default=128, help="cap on the timed training batch")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--one", nargs=2, metavar=("NET", "PROFILE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.one:
        print(json.dumps(run_one(args.one[0], args.one[1], args.reps, args.max_batch, args.device)))
        return 0
    print(f"machine: {machine()}")
    print("memory: peak RSS (ru_maxrss) delta over the post-build baseline, fresh process per row")
    rows = []
    for net in args.nets:
        for prof in args.profiles:
            cmd = [sys.executable, __file__, "--one", net, prof, "--reps", str(args.reps),
                   "--max-batch", str(args.max_batch), "--device", args.device]
            if args.threads:
                cmd += ["--threads", str(args.threads)]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                print(f"{net}/{prof}: failed\n{r.stderr[-2000:]}")
                continue
            rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
    hdr = f"{'net':9s} {'profile':7s} {'params':>10s} {'input':28s} {'fwd ms/s':>9s} {'bwd ms/s':>9s} " \
          f"{'infer ms':>9s} {'peak+ MB':>9s}"
    print(hdr)
    for r in rows:
        print(f"{r['net']:9s} {r['profile']:7s} {r['params']:>10,d} {r['shape']:28s} {r['fwd_ms_per_sample']:9.1f} "
              f"{r['bwd_ms_per_sample']:9.1f} {r['infer_ms_per_sample']:9.1f} {r['peak_delta_mb']:9.1f}")
    for r in rows:
        if "views_8_ms" in r:
            print(f"rotnet {r['profile']}: a rig's rotations, one view {r['views_1_ms']:.2f} ms, "
                  f"8 views (4 turns x mirror) {r['views_8_ms']:.2f} ms (x{r['views_8_ms'] / r['views_1_ms']:.1f})")
    by = {(r["net"], r["profile"]): r for r in rows}
    for net in args.nets:
        a, b = by.get((net, "cpu")), by.get((net, "paper"))
        if a and b:
            print(f"{net}: paper/cpu ratios: params x{b['params'] / a['params']:.1f}, train time/sample "
                  f"x{(b['fwd_ms_per_sample'] + b['bwd_ms_per_sample']) / (a['fwd_ms_per_sample'] + a['bwd_ms_per_sample']):.1f}, "
                  f"inference x{b['infer_ms_per_sample'] / a['infer_ms_per_sample']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
