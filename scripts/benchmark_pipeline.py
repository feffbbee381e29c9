#!/usr/bin/env python
"""Benchmark the rigging pipeline: per-stage medians, batch throughput, peak RSS.

    python scripts/benchmark_pipeline.py [--sizes 8200] [--repeat 5] [--batch 6] [--jobs 2] [--weights DIR]

The input is made here, so the benchmark runs on a fresh machine: an anny body (the
``data`` extra; else the procedural humanoid of ``autorig demo``) in the walk pose,
decimated to each size and written as an OBJ the way exported game characters are
(``v``/``vt``/``vn``, a material, a smoothing group). A Mixamo-style character of 8.2K
vertices is the reference size: just above ``--max-vertices`` 8000, so ``load``
includes the decimation and the weights are transferred back.

**In-process, per size** (a child process per size, so its peak RSS is its own): the
same :class:`autorig.pipeline.Pipeline` networks run the file with ``overlap=False``
(the baseline: every stage in sequence, as before the overlap) and ``overlap=True``
(the default), alternating, after one warm-up run of each; the median of ``--repeat``
runs per stage is reported, and the ratio baseline / new of the totals. Their rigs
are checked to be identical. A plain ``trimesh.load`` of the same OBJ is shown for scale.

**Batch** (``--batch N`` meshes, poses and yaws varied): a shell loop of N ``autorig
rig`` processes (the baseline: what rigging a folder took before batches), then
``autorig rig FOLDER -o OUT --jobs J`` for J = 1 and ``--jobs``; throughput is meshes
per wall-clock second, process and worker start-up included. Peak RSS is the largest
process of each run (for ``--jobs`` > 1: the largest worker).

Timings on a shared machine move with its load, so the load average is printed at
the start and the end; compare the ratios of one run, not figures across runs.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def load_average() -> str:
    try:
        return "%.1f %.1f %.1f" % os.getloadavg()
    except OSError:
        return "unknown"


def machine(threads: int | None = None) -> str:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import torch

    return (f"{cpu}; {os.cpu_count()} logical CPUs; torch {torch.__version__} with {threads or torch.get_num_threads()} "
            f"threads; python {platform.python_version()}; {platform.system()} {platform.release()}")


# ----------------------------------------------------------------------------------
# Inputs
# ----------------------------------------------------------------------------------


def character(pose: str = "walk", yaw: float = 0.0, seed: int = 0):
    """(verts, faces, description): an anny body when anny is installed, else the procedural humanoid."""
    import numpy as np

    from autorig.commands.demo import anny_character, procedural_humanoid

    try:
        c = anny_character(seed, pose)
        v, f, desc = np.asarray(c.verts), np.asarray(c.faces), "anny body"
    except ImportError:
        p = procedural_humanoid(pose, target_vertices=16000, seed=seed)
        v, f, desc = p.verts, p.faces, "procedural humanoid (anny not installed)"
    if yaw:
        from autorig.geometry.rotations import axis_rotation

        v = v @ axis_rotation("Y", np.asarray(np.radians(yaw))).T
    return v, f, desc


def write_game_obj(path: Path, verts, faces, n: int) -> int:
    """Decimate to about ``n`` vertices and write an OBJ as exporters do; returns the vertex count."""
    import numpy as np

    from autorig.geometry.mesh_ops import decimate

    v, f = (verts, faces) if len(verts) <= n else decimate(verts, faces, n)
    v, f = np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)
    c = v - v.mean(0)  # cylindrical UVs: a texture layout without the cost of a real unwrap
    uv = np.stack([(np.arctan2(c[:, 0], c[:, 2]) / (2 * np.pi)) % 1.0, (c[:, 1] - c[:, 1].min()) / np.ptp(c[:, 1])], 1)
    with open(path, "w") as fh:
        fh.write("# autorig benchmark character\nmtllib character.mtl\no Character\n")
        np.savetxt(fh, v, fmt="v %.6f %.6f %.6f")
        np.savetxt(fh, uv, fmt="vt %.6f %.6f")
        np.savetxt(fh, vn, fmt="vn %.6f %.6f %.6f")
        fh.write("g Body\nusemtl Skin\ns 1\n")
        idx = np.repeat(f + 1, 3, axis=1)
        np.savetxt(fh, idx, fmt="f %d/%d/%d %d/%d/%d %d/%d/%d")
    (path.parent / "character.mtl").write_text("newmtl Skin\nKd 0.8 0.7 0.6\n")
    return len(v)


def _models(weights: str | None):
    from autorig.pipeline import Models

    if weights:
        return Models.load(weights, "cpu"), f"checkpoints in {weights}"
    from autorig.pipeline import _default_weights

    w, _ = _default_weights()
    return Models.load(w, "cpu"), "shipped weights"


# ----------------------------------------------------------------------------------
# In-process stages
# ----------------------------------------------------------------------------------


def child(n: int, weights: str | None, repeat: int) -> dict:
    import resource

    import numpy as np
    import trimesh

    from autorig.pipeline import Pipeline

    v, f, desc = character()
    with tempfile.TemporaryDirectory() as td:
        path = Path(td) / "character.obj"
        nv = write_game_obj(path, v, f, n)
        base = []
        for _ in range(max(repeat, 1)):
            t0 = time.perf_counter()
            trimesh.load(str(path), process=False)
            base.append(time.perf_counter() - t0)
        models, mdesc = _models(weights)
        pipes = {"baseline": Pipeline(weights=models, max_vertices=8000, overlap=False),
                 "new": Pipeline(weights=models, max_vertices=8000, overlap=True)}
        last = {k: p.run(path) for k, p in pipes.items()}  # warm-up: first-call allocations, lazy imports
        runs: dict[str, list[dict]] = {k: [] for k in pipes}
        for i in range(max(repeat, 1)):
            order = list(pipes) if i % 2 == 0 else list(pipes)[::-1]  # alternate who goes first
            for k in order:
                last[k] = pipes[k].run(path)
                runs[k].append(dict(last[k].timings))
        same = all(np.array_equal(getattr(last["baseline"], a), getattr(last["new"], a))
                   for a in ("posed_joints", "bind_joints", "weights", "unposed_verts"))
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    med = {k: {s: statistics.median(r.get(s, 0.0) for r in rs) for s in rs[0]} for k, rs in runs.items()}
    return {"vertices": nv, "working_vertices": int(last["new"].stats.working_vertices), "character": desc,
            "median": med, "totals": {k: [r["total"] for r in rs] for k, rs in runs.items()},
            "identical_rigs": bool(same), "trimesh_load_s": statistics.median(base), "peak_rss_mb": rss_mb,
            "models": mdesc, "grid": pipes["new"].resolution}


# ----------------------------------------------------------------------------------
# Batch
# ----------------------------------------------------------------------------------


def _timed_rss(cmd: list[str], env: dict) -> tuple[float, float, int]:
    """(wall s, peak RSS MB of the largest process, exit code) of ``cmd`` run through a wrapper.

    The wrapper's RUSAGE_CHILDREN covers the command and every process it waited for
    (the batch's workers), and nothing the benchmark ran before."""
    code = ("import resource, subprocess, sys, time, json; t = time.perf_counter(); "
            "rc = subprocess.call(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL); "
            "print(json.dumps([time.perf_counter() - t, "
            "resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0, rc]))")
    p = subprocess.run([sys.executable, "-c", code, *cmd], capture_output=True, text=True, env=env)
    wall, rss, rc = json.loads(p.stdout.strip().splitlines()[-1])
    return wall, rss, rc


def batch(n_meshes: int, jobs: int, weights: str | None, size: int) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    rig = [sys.executable, "-m", "autorig", "rig"]
    extra = ["--format", "glb,json"] + (["--weights", weights] if weights else [])
    poses = ["walk", "wave", "crouch", "tpose"]
    rows = []
    with tempfile.TemporaryDirectory() as td:
        src = Path(td) / "in"
        src.mkdir()
        for i in range(n_meshes):
            v, f, _ = character(poses[i % len(poses)], yaw=37.0 * i, seed=i // len(poses))
            d = Path(td) / f"m{i}"
            d.mkdir()
            write_game_obj(d / "character.obj", v, f, size)
            shutil.move(d / "character.obj", src / f"character_{i:02d}.obj")
        shutil.move(Path(td) / "m0" / "character.mtl", src / "character.mtl")
        files = sorted(src.glob("*.obj"))
        # Baseline: one process per mesh, as a shell loop over the folder runs them.
        wall, rss, reports = 0.0, 0.0, []
        for f in files:
            out = Path(td) / "loop" / f.stem
            w, r, rc = _timed_rss(rig + [str(f), "-o", str(out)] + extra, env)
            wall, rss = wall + w, max(rss, r)
            if rc != 0:
                raise RuntimeError(f"autorig rig {f.name} failed (exit {rc})")
            reports.append({"process_s": w, **json.loads((out / "report.json").read_text())["timings_s"]})
        rows.append({"run": f"{n_meshes} x autorig rig (baseline)", "wall_s": wall, "peak_rss_mb": rss,
                     "fresh_process": reports})
        for j in sorted({1, jobs}):
            out = Path(td) / f"out-j{j}"
            w, r, rc = _timed_rss(rig + [str(src), "-o", str(out), "--jobs", str(j)] + extra, env)
            if rc != 0:
                raise RuntimeError(f"autorig rig --jobs {j} failed (exit {rc})")
            rows.append({"run": f"autorig rig FOLDER --jobs {j}", "wall_s": w, "peak_rss_mb": r})
    for r in rows:
        r["meshes_per_s"] = n_meshes / r["wall_s"]
    return rows


# ----------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="8200", help="vertex counts of the in-process runs (default: 8200)")
    ap.add_argument("--weights", default=None, help="checkpoint folder (default: the shipped weights)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs of each variant per size (default: 5)")
    ap.add_argument("--batch", type=int, default=6, help="meshes in the batch runs; 0 skips them (default: 6)")
    ap.add_argument("--batch-size", type=int, default=8200, help="vertices of each batch mesh (default: 8200)")
    ap.add_argument("--jobs", type=int, default=2, help="workers of the parallel batch run (default: 2)")
    ap.add_argument("--threads", type=int, default=max(1, (os.cpu_count() or 1) - 1),
                    help="torch intra-op threads in the in-process children (default: cores - 1, as the CLI)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        import torch

        torch.set_num_threads(args.threads)
        print(json.dumps(child(args.child, args.weights, args.repeat)))
        return 0
    print(f"machine: {machine(args.threads)}")
    print(f"load average at start: {load_average()} (the machine is shared: compare ratios within this run)")
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    rows = []
    for n in sizes:
        cmd = [sys.executable, __file__, "--child", str(n), "--repeat", str(args.repeat), "--threads",
               str(args.threads)] + (["--weights", args.weights] if args.weights else [])
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            print(f"size {n}: failed\n{p.stderr[-3000:]}", file=sys.stderr)
            return 1
        rows.append(json.loads(p.stdout.strip().splitlines()[-1]))
    print(f"input: {rows[0]['character']}, OBJ with v/vt/vn; networks: {rows[0]['models']}; SDF grid "
          f"{rows[0]['grid']}^3; networks on <= 8000 vertices; medians of {args.repeat} runs after a warm-up")
    for r in rows:
        stages = [s for s in r["median"]["new"] if s != "total"]
        print(f"\n{r['vertices']} vertices (networks on {r['working_vertices']}); rigs identical: "
              f"{r['identical_rigs']}; peak RSS {r['peak_rss_mb']:.0f} MB; plain trimesh.load {r['trimesh_load_s']:.3f} s")
        print(f"{'stage':<10} {'baseline':>9} {'new':>9}")
        for s in stages + ["total"]:
            b, nw = r["median"]["baseline"].get(s, 0.0), r["median"]["new"].get(s, 0.0)
            print(f"{s:<10} {b:>9.3f} {nw:>9.3f}")
        tb, tn = r["median"]["baseline"]["total"], r["median"]["new"]["total"]
        print(f"total baseline / new: {tb / tn:.2f}x; all totals: baseline "
              f"{', '.join(f'{x:.2f}' for x in r['totals']['baseline'])}; new "
              f"{', '.join(f'{x:.2f}' for x in r['totals']['new'])}")
        if 6000 <= r["vertices"] <= 10000:
            print(f"8K target (in-process total <= 1.5 s): {tn:.2f} s -> {'met' if tn <= 1.5 else 'NOT met'}")
    brows = []
    if args.batch > 0:
        brows = batch(args.batch, args.jobs, args.weights, args.batch_size)
        print(f"\nbatch of {args.batch} meshes of about {args.batch_size} vertices (outputs glb,json):")
        print(f"{'run':<34} {'wall s':>7} {'mesh/s':>7} {'RSS MB':>7}")
        for b in brows:
            print(f"{b['run']:<34} {b['wall_s']:>7.1f} {b['meshes_per_s']:>7.2f} {b['peak_rss_mb']:>7.0f}")
        fresh = brows[0]["fresh_process"]
        med = {k: statistics.median(r[k] for r in fresh) for k in ("process_s", "load", "total")}
        print(f"one autorig rig process (median of {len(fresh)}): {med['process_s']:.2f} s whole process; "
              f"report.json timings_s.total {med['total']:.2f} s, of which load {med['load']:.2f} s (a fresh "
              "process's load also imports trimesh and torch; compare the warm load above)")
        par = brows[-1]
        print(f"throughput target (>= 1 mesh/s with --jobs {args.jobs}): {par['meshes_per_s']:.2f} -> "
              f"{'met' if par['meshes_per_s'] >= 1.0 else 'NOT met'}; peak RSS target (<= 1500 MB per worker): "
              f"{par['peak_rss_mb']:.0f} MB -> {'met' if par['peak_rss_mb'] <= 1500 else 'NOT met'}")
    print(f"\nload average at end: {load_average()}")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": machine(args.threads), "rows": rows, "batch": brows},
                                              indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
