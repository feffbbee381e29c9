#!/usr/bin/env python
"""Benchmark the rigging pipeline: per-stage medians, fresh-process cost, batch throughput, peak RSS.

    python scripts/benchmark_pipeline.py [--sizes 8200] [--repeat 5] [--fresh 5] [--fresh-sizes 8200,6000]
                                         [--batch 24] [--jobs 2] [--ray [--ray-rounds 2]]
                                         [--baseline-src DIR] [--weights DIR] [--json FILE]

The input is made here, so the benchmark runs on a fresh machine: an anny body (the
``data`` extra; else the procedural humanoid of ``autorig demo``) in the walk pose,
decimated to each size and written as an OBJ the way exported game characters are
(``v``/``vt``/``vn``, a material, a smoothing group). A Mixamo-style character of 8.2K
vertices is the reference size: just above ``--max-vertices`` 8000, so ``load``
includes the decimation and the weights are transferred back.

**Baseline.** Every figure is measured for this code and for a baseline in the same
run, alternating, so the machine's load moves both alike. ``--baseline-src DIR`` is a
source tree of the code to compare with (e.g. ``git archive COMMIT autorig | tar -x -C
DIR``): it is put first on ``PYTHONPATH`` for the baseline runs. Without it the
baseline is this code with ``Pipeline(overlap=False)`` in-process, and the fresh-process
and batch runs have no baseline.

**In-process, per size** (a child process per variant and size, so its peak RSS is its
own): after one warm-up run, ``--repeat`` runs of the same file; the median per stage
(report.json ``timings_s``) and of ``total`` (the whole ``Pipeline.run``). Variants:
``prev`` (the baseline tree, its default pipeline), ``seq`` (this code, every stage in
sequence: ``overlap=False``) and ``new`` (this code, ``overlap=True``, the default).
Their rigs are checked to be identical. A plain ``trimesh.load`` is shown for scale.

**Fresh process** (``--fresh`` runs per variant and ``--fresh-sizes`` size,
alternating): ``autorig rig OBJ -o OUT
--format glb,json`` as a user runs it once; the wall clock of the whole process
(interpreter start, imports, network load, rig, writing) and report.json's
``timings_s.total`` (``Pipeline.run`` only: in a fresh process its ``load`` stage also
pays the first imports of numpy's helpers and torch).

**Batch** (``--batch`` meshes, poses and yaws varied; ``--jobs`` 1 and J): ``autorig
rig FOLDER -o OUT --jobs J --format glb,json``. Two throughputs: *whole batch* = meshes
/ wall clock of the command, worker start-up (spawn, imports, network load) and the
first mesh's one-off imports included; *amortised* = the meshes after the first J /
the time between the J-th and the last completion (report.json times), which is what
a batch large enough to hide the start-up tends to; and the CPU seconds per mesh (user +
system of the command and its workers, start-up included), which move much less with
the load. Peak RSS is the largest process of each run (for J > 1: the largest worker).

**Ray** (``--ray``, the ``ray`` extra; in place of the batch section): the same batch,
``--jobs J`` and ``--ray --ray-workers J`` (a local Ray instance the command starts and
ends), alternating for ``--ray-rounds`` rounds; medians per mode. Ray's overhead per mesh
is measured two ways: the amortised seconds per mesh, ``--ray`` over ``--jobs J``, minus
one (the start-up of the Ray instance is in the whole batch only), and the workers' idle
time per mesh (their time from the first rig's start to the last rig's end that was not
spent in a rig, as summary.csv times them), whose difference over the rig time is much
less moved by the machine's load. From the CPU seconds per mesh of ``--jobs J``, times one
plus the larger of the two overheads, it prints an *estimate* of the throughput of N nodes x C cores, assuming
each core runs one worker at the speed measured here and that the driver, the network and
the storage keep up: a figure to plan with, not a measurement.

Timings on a shared machine move with its load: the CPU, core count and load average
are printed with every section; compare the ratios of one run, not figures across runs.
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
# A baseline child imports autorig from its own tree (variant_env), not from this checkout.
sys.path.insert(0, os.environ.get("AUTORIG_BENCH_SRC") or str(ROOT))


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
    from autorig.weights import load_default_weights

    return Models.load(load_default_weights(), "cpu"), "shipped weights"


# ----------------------------------------------------------------------------------
# Variants
# ----------------------------------------------------------------------------------


def variant_env(src: str | None) -> dict:
    """Environment that imports autorig from ``src`` (a baseline tree) or from this checkout.

    Commands run with the tree as working directory too (:func:`run_in`): ``python -m``
    puts the working directory first on ``sys.path``, before ``PYTHONPATH``, and spawned
    batch workers inherit the parent's ``sys.path``."""
    first = str(Path(src).resolve()) if src else str(ROOT)
    return dict(os.environ, PYTHONPATH=first + os.pathsep + os.environ.get("PYTHONPATH", ""),
                AUTORIG_BENCH_SRC=first)


def tree_of(env: dict) -> str:
    return env["AUTORIG_BENCH_SRC"]


# ----------------------------------------------------------------------------------
# In-process stages
# ----------------------------------------------------------------------------------


def child(n: int, weights: str | None, repeat: int, overlap: bool, rig_out: str) -> dict:
    import resource

    import numpy as np

    import autorig
    from autorig.pipeline import Pipeline

    v, f, desc = character()
    with tempfile.TemporaryDirectory() as td:
        path = Path(td) / "character.obj"
        nv = write_game_obj(path, v, f, n)
        base = []
        try:
            import trimesh

            for _ in range(max(repeat, 1)):
                t0 = time.perf_counter()
                trimesh.load(str(path), process=False)
                base.append(time.perf_counter() - t0)
        except ImportError:
            base = [float("nan")]
        models, mdesc = _models(weights)
        pipe = Pipeline(weights=models, max_vertices=8000, overlap=overlap)
        last = pipe.run(path)  # warm-up: first-call allocations, lazy imports
        runs = []
        for _ in range(max(repeat, 1)):
            last = pipe.run(path)
            runs.append(dict(last.timings))
        np.savez(rig_out, **{a: getattr(last, a) for a in ("posed_joints", "bind_joints", "weights",
                                                          "unposed_verts")})
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    stages = list(runs[0])
    return {"vertices": nv, "working_vertices": int(last.stats.working_vertices), "character": desc,
            "median": {s: statistics.median(r.get(s, 0.0) for r in runs) for s in stages},
            "totals": [r["total"] for r in runs], "trimesh_load_s": statistics.median(base),
            "peak_rss_mb": rss_mb, "models": mdesc, "grid": pipe.resolution,
            "autorig_from": str(Path(autorig.__file__).parent)}


def in_process(sizes, args) -> list[dict]:
    variants = ([("prev", args.baseline_src, True)] if args.baseline_src else []) + \
        [("seq", None, False), ("new", None, True)]
    rows = []
    with tempfile.TemporaryDirectory() as td:
        for n in sizes:
            res = {}
            for name, src, overlap in variants:
                rig = str(Path(td) / f"{name}-{n}.npz")
                cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(n), "--repeat", str(args.repeat), "--threads",
                       str(args.threads), "--child-overlap", str(int(overlap)), "--child-out", rig] + \
                    (["--weights", args.weights] if args.weights else [])
                env = variant_env(src)
                p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree_of(env))
                if p.returncode != 0:
                    raise RuntimeError(f"in-process {name} {n}: failed\n{p.stderr[-3000:]}")
                res[name] = json.loads(p.stdout.strip().splitlines()[-1])
                res[name]["rig"] = rig
                if Path(res[name]["autorig_from"]).parent != Path(tree_of(env)):
                    raise RuntimeError(f"in-process {name} imported autorig from {res[name]['autorig_from']}")
            import numpy as np

            ref = dict(np.load(res["new"]["rig"]))
            same = {k: all(np.array_equal(ref[a], np.load(r["rig"])[a]) for a in ref)
                    for k, r in res.items() if k != "new"}
            rows.append({"size": n, "variants": res, "identical_to_new": same, "load_average": load_average()})
    return rows


# ----------------------------------------------------------------------------------
# Fresh processes and batches
# ----------------------------------------------------------------------------------


def _timed_rss(cmd: list[str], env: dict, cpu: bool = False):
    """(wall s, peak RSS MB of the largest process, exit code[, CPU s]) of ``cmd`` run through a wrapper.

    The wrapper's RUSAGE_CHILDREN covers the command and every process it waited for
    (the batch's workers), and nothing the benchmark ran before; CPU s is their user +
    system time, which moves much less with the machine's load than the wall clock."""
    code = ("import resource, subprocess, sys, time, json; t = time.perf_counter(); "
            "rc = subprocess.call(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL); "
            "u = resource.getrusage(resource.RUSAGE_CHILDREN); "
            "print(json.dumps([time.perf_counter() - t, u.ru_maxrss / 1024.0, rc, u.ru_utime + u.ru_stime]))")
    p = subprocess.run([sys.executable, "-c", code, *cmd], capture_output=True, text=True, env=env, cwd=tree_of(env))
    wall, rss, rc, cpu_s = json.loads(p.stdout.strip().splitlines()[-1])
    return (wall, rss, rc, cpu_s) if cpu else (wall, rss, rc)


RIG = [sys.executable, "-m", "autorig", "rig"]


def _variants(args) -> list[tuple[str, str | None]]:
    return ([("prev", args.baseline_src)] if args.baseline_src else []) + [("new", None)]


def check_trees(args) -> None:
    """Each variant's ``python -m autorig`` must import its own tree: checked, not assumed."""
    for name, src in _variants(args):
        env = variant_env(src)
        code = "import autorig, pathlib; print(pathlib.Path(autorig.__file__).resolve().parent.parent)"
        got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                             cwd=tree_of(env)).stdout.strip()
        if Path(got) != Path(tree_of(env)):
            raise RuntimeError(f"variant {name} imports autorig from {got}, not {tree_of(env)}")


def fresh(args, td: Path, size: int) -> dict:
    v, f, _ = character()
    obj = td / f"fresh-{size}" / "character.obj"
    obj.parent.mkdir(parents=True)
    nv = write_game_obj(obj, v, f, size)
    extra = ["--format", "glb,json"] + (["--weights", args.weights] if args.weights else [])
    out: dict[str, list[dict]] = {name: [] for name, _ in _variants(args)}
    for i in range(max(args.fresh, 1)):
        order = _variants(args) if i % 2 == 0 else _variants(args)[::-1]
        for name, src in order:
            o = obj.parent / f"{name}-{i}"
            w, rss, rc = _timed_rss(RIG + [str(obj), "-o", str(o)] + extra, variant_env(src))
            if rc != 0:
                raise RuntimeError(f"fresh autorig rig ({name}) failed (exit {rc})")
            t = json.loads((o / "report.json").read_text())["timings_s"]
            out[name].append({"wall_s": w, "peak_rss_mb": rss, **t})
    return {"vertices": nv, "load_average": load_average(),
            "variants": {k: {"median": {s: statistics.median(r.get(s, 0.0) for r in rs) for s in rs[0]}, "runs": rs}
                         for k, rs in out.items()}}


def make_batch(n_meshes: int, size: int, folder: Path) -> None:
    poses = ["walk", "wave", "crouch", "tpose"]
    folder.mkdir(parents=True)
    for i in range(n_meshes):
        v, f, _ = character(poses[i % len(poses)], yaw=37.0 * i, seed=i // len(poses))
        write_game_obj(folder / f"character_{i:02d}.obj", v, f, size)
    # write_game_obj names the same character.mtl beside every mesh: one is enough.


def batch(args, td: Path) -> list[dict]:
    src = td / "batch-in"
    make_batch(args.batch, args.batch_size, src)
    rows = []
    for j in sorted({1, args.jobs}):
        for name, tree in _variants(args):
            r = _batch_run(args, src, td / f"batch-{name}-j{j}", ["--jobs", str(j)], j, variant_env(tree), name)
            rows.append({"variant": name, "jobs": j, **r})
    return rows


# ----------------------------------------------------------------------------------


def _batch_run(args, src: Path, out: Path, mode: list[str], j: int, env: dict, label: str) -> dict:
    """One ``autorig rig FOLDER`` run: wall, throughputs (see the module docstring), RSS, CPU."""
    extra = ["--format", "glb,json"] + (["--weights", args.weights] if args.weights else [])
    t_start = time.time()
    w, rss, rc, cpu_s = _timed_rss(RIG + [str(src), "-o", str(out)] + mode + extra, env, cpu=True)
    if rc != 0:
        raise RuntimeError(f"autorig rig FOLDER {' '.join(mode)} ({label}) failed (exit {rc})")
    done = sorted((p.stat().st_mtime - t_start) for p in out.glob("*/report.json"))
    if len(done) != args.batch:
        raise RuntimeError(f"{' '.join(mode)} ({label}): {len(done)} of {args.batch} meshes rigged")
    steady = (len(done) - j) / (done[-1] - done[j - 1]) if len(done) > j and done[-1] > done[j - 1] \
        else float("nan")
    # Worker idle time per mesh: the J workers' time from the first rig's start to the last
    # rig's end, less the seconds the rigs themselves took (summary.csv, timed in the worker).
    # Load slows both alike, so it shows the dispatch overhead better than a throughput does.
    import csv

    with open(out / "summary.csv", newline="") as fh:
        secs = {Path(r["output"]).name: float(r["seconds"]) for r in csv.DictReader(fh) if r["seconds"]}
    ends = {p.parent.name: p.stat().st_mtime - t_start for p in out.glob("*/report.json")}
    first_start = min(ends[k] - secs[k] for k in ends)
    idle = (j * (max(ends.values()) - first_start) - sum(secs.values())) / len(ends)
    return {"wall_s": w, "whole_batch_mesh_per_s": args.batch / w, "amortised_mesh_per_s": steady,
            "first_done_s": done[j - 1], "peak_rss_mb": rss, "cpu_s_per_mesh": cpu_s / args.batch,
            "rig_s_per_mesh": sum(secs.values()) / len(secs), "idle_s_per_mesh": idle,
            "load_average": load_average()}


def ray_batch(args, td: Path) -> dict:
    """``--jobs J`` against ``--ray --ray-workers J`` on one folder, alternating rounds."""
    src = td / "batch-in"
    if not src.is_dir():
        make_batch(args.batch, args.batch_size, src)
    j = args.jobs
    env = variant_env(None)
    runs: dict[str, list[dict]] = {"jobs": [], "ray": []}
    for r in range(args.ray_rounds):
        order = ["jobs", "ray"] if r % 2 == 0 else ["ray", "jobs"]
        for mode in order:
            # "local": a fresh instance each run, never one left running on this machine.
            flags = ["--jobs", str(j)] if mode == "jobs" else ["--ray=local", "--ray-workers", str(j)]
            runs[mode].append(_batch_run(args, src, td / f"raycmp-{mode}-{r}", flags, j, env, mode))
    med = {m: {k: statistics.median(x[k] for x in rs) for k in rs[0] if k != "load_average"}
           for m, rs in runs.items()}
    ov = med["jobs"]["amortised_mesh_per_s"] / med["ray"]["amortised_mesh_per_s"] - 1.0
    idle = (med["ray"]["idle_s_per_mesh"] - med["jobs"]["idle_s_per_mesh"]) / med["jobs"]["rig_s_per_mesh"]
    return {"jobs": j, "rounds": args.ray_rounds, "runs": runs, "median": med, "overhead_per_mesh": ov,
            "idle_overhead_per_mesh": idle,
            # CPU seconds (counted for --jobs, start-up included), which move much less with the
            # load than wall clocks, times the larger of Ray's two overheads where positive
            "core_s_per_mesh": med["jobs"]["cpu_s_per_mesh"] * (1.0 + max(0.0, ov, idle))}


def print_ray(rb: dict, args) -> None:
    j = rb["jobs"]
    print(f"\nray: {args.batch} meshes of about {args.batch_size} vertices, --jobs {j} against --ray --ray-workers "
          f"{j} (a local instance), medians of {rb['rounds']} alternating rounds")
    print(f"{'mode':<8}{'wall s':>8}{'whole mesh/s':>14}{'amortised mesh/s':>18}{'1st J done s':>14}"
          f"{'CPU s/mesh':>12}{'rig s/mesh':>12}{'idle s/mesh':>13}{'peak RSS MB':>13}")
    for mode, m in rb["median"].items():
        print(f"{mode:<8}{m['wall_s']:>8.1f}{m['whole_batch_mesh_per_s']:>14.2f}{m['amortised_mesh_per_s']:>18.2f}"
              f"{m['first_done_s']:>14.1f}{m['cpu_s_per_mesh']:>12.2f}{m['rig_s_per_mesh']:>12.2f}"
              f"{m['idle_s_per_mesh']:>13.2f}{m['peak_rss_mb']:>13.0f}")
    print("(ray's CPU s/mesh counts the command and the Ray processes it waited for; the workers Ray's raylet "
          "starts may be missing from it)")
    for mode, rs in rb["runs"].items():
        print(f"  {mode} rounds, amortised mesh/s: " + ", ".join(f"{x['amortised_mesh_per_s']:.2f}" for x in rs)
              + "; load averages: " + "; ".join(x["load_average"] for x in rs))
    print("(rig s/mesh: each rig's own seconds in its worker, summary.csv; idle s/mesh: the workers' time from "
          "the first rig's start to the last one's end not spent in a rig, per mesh)")
    ov, idle = rb["overhead_per_mesh"], rb["idle_overhead_per_mesh"]
    spread = {m: (min(x["amortised_mesh_per_s"] for x in rs), max(x["amortised_mesh_per_s"] for x in rs))
              for m, rs in rb["runs"].items()}
    print(f"Ray's overhead per mesh (target <= 10%): amortised s/mesh, --ray over --jobs {j}, minus 1: "
          f"{100 * ov:+.1f}% (the rounds span " + ", ".join(f"{m} {a:.2f}-{b:.2f}" for m, (a, b) in spread.items())
          + f" mesh/s); extra worker idle time over the rig time: {100 * idle:+.1f}% -> "
          f"{'met' if max(ov, idle) <= 0.10 else 'NOT met'}")
    c = rb["core_s_per_mesh"]
    print(f"\nESTIMATE, not a measurement: {c:.2f} core-seconds per mesh (the CPU seconds per mesh of --jobs {j}, "
          f"start-up included, times 1 + the larger of Ray's two overheads), one worker per core, linear in the "
          f"cores, the driver, network and storage keeping up:")
    cores = [int(x) for x in args.estimate_cores.split(",") if x.strip()]
    print(f"{'nodes':>6}" + "".join(f"{f'x {k} cores: mesh/s':>22}{'50k meshes h':>14}" for k in cores))
    for n in (1, 2, 4, 8, 16):
        print(f"{n:>6}" + "".join(f"{n * k / c:>22.1f}{50000 / (n * k / c) / 3600:>14.2f}" for k in cores))


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}x" if b else "-"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="8200", help="vertex counts of the in-process runs (default: 8200)")
    ap.add_argument("--weights", default=None, help="checkpoint folder (default: the shipped weights)")
    ap.add_argument("--repeat", type=int, default=5, help="timed in-process runs per variant and size (default: 5)")
    ap.add_argument("--fresh", type=int, default=5, help="fresh autorig rig processes per variant; 0 skips (default: 5)")
    ap.add_argument("--fresh-sizes", default="8200,6000",
                    help="vertex counts of the fresh-process runs (default: 8200,6000: above and below "
                         "--max-vertices, with and without decimation and weight transfer)")
    ap.add_argument("--batch", type=int, default=24, help="meshes in the batch runs; 0 skips them (default: 24)")
    ap.add_argument("--batch-size", type=int, default=8200, help="vertices of each batch mesh (default: 8200)")
    ap.add_argument("--jobs", type=int, default=2, help="workers of the parallel batch run (default: 2)")
    ap.add_argument("--ray", action="store_true",
                    help="also compare the batch on a local Ray instance with --jobs J (needs the ray extra)")
    ap.add_argument("--ray-rounds", type=int, default=2, help="alternating --jobs/--ray rounds (default: 2)")
    ap.add_argument("--estimate-cores", default="16,64", help="cores per node in the scaling estimate (default: 16,64)")
    ap.add_argument("--baseline-src", default=None, metavar="DIR",
                    help="source tree of the code to compare with, first on PYTHONPATH for the baseline runs")
    ap.add_argument("--threads", type=int, default=max(1, (os.cpu_count() or 1) - 1),
                    help="torch intra-op threads in the in-process children (default: cores - 1, as the CLI)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-overlap", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--child-out", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        import torch

        torch.set_num_threads(args.threads)
        print(json.dumps(child(args.child, args.weights, args.repeat, bool(args.child_overlap), args.child_out)))
        return 0
    if args.baseline_src and not (Path(args.baseline_src) / "autorig" / "__init__.py").is_file():
        print(f"--baseline-src {args.baseline_src}: no autorig package there", file=sys.stderr)
        return 2
    if args.ray:
        try:
            import ray  # noqa: F401
        except ImportError:
            print("--ray needs the ray extra: pip install -e \".[ray]\"", file=sys.stderr)
            return 2
    print(f"machine: {machine(args.threads)}")
    print(f"load average at start: {load_average()} (the machine is shared: compare ratios within this run)")
    print(f"baseline: {'the tree ' + args.baseline_src if args.baseline_src else 'this code, overlap off'}")
    report: dict = {"machine": machine(args.threads), "baseline_src": args.baseline_src}
    check_trees(args)

    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    rows = in_process(sizes, args) if sizes else []
    report["in_process"] = rows
    for r in rows:
        vs = r["variants"]
        new = vs["new"]
        print(f"\nin-process, {new['vertices']} vertices (networks on {new['working_vertices']}), "
              f"{new['character']}, SDF grid {new['grid']}^3, medians of {args.repeat} runs after a warm-up; "
              f"load average {r['load_average']}")
        print("rigs identical to new: " + ", ".join(f"{k} {v}" for k, v in r["identical_to_new"].items())
              + f"; peak RSS " + ", ".join(f"{k} {v['peak_rss_mb']:.0f} MB" for k, v in vs.items())
              + f"; plain trimesh.load {new['trimesh_load_s']:.3f} s")
        stages = [s for s in new["median"] if s != "total"]
        names = list(vs)
        print(f"{'stage':<10}" + "".join(f"{k:>9}" for k in names))
        for s in stages + ["total"]:
            print(f"{s:<10}" + "".join(f"{vs[k]['median'].get(s, 0.0):>9.3f}" for k in names))
        tn = new["median"]["total"]
        print("total ratios (baseline / new): " + ", ".join(
            f"{k} {_ratio(vs[k]['median']['total'], tn)}" for k in names if k != "new"))
        if 6000 <= new["vertices"] <= 10000:
            print(f"8K target (warm in-process timings_s.total <= 1.5 s): {tn:.2f} s -> "
                  f"{'met' if tn <= 1.5 else 'NOT met'}")

    with tempfile.TemporaryDirectory() as tmp:
        td = Path(tmp)
        if args.fresh > 0:
            report["fresh"] = []
            for size in [int(x) for x in args.fresh_sizes.split(",") if x.strip()]:
                fr = fresh(args, td, size)
                report["fresh"].append(fr)
                vs = fr["variants"]
                keys = ["wall_s", "total", "load", "decimate", "sdf", "jointnet", "bind", "geodesic", "skinnet",
                        "transfer", "peak_rss_mb"]
                names = list(vs)
                print(f"\nfresh process: autorig rig OBJ ({fr['vertices']} vertices) --format glb,json, median of "
                      f"{args.fresh} per variant, alternating; load average {fr['load_average']}")
                print(f"{'figure':<24}" + "".join(f"{k:>9}" for k in names))
                for k in keys:
                    label = {"wall_s": "whole process wall s", "total": "report timings_s.total",
                             "peak_rss_mb": "peak RSS MB"}.get(k, f"  of which {k}")
                    print(f"{label:<24}" + "".join(f"{vs[n]['median'].get(k, 0.0):>9.3f}" for n in names))
                if "prev" in vs:
                    p, nw = vs["prev"]["median"], vs["new"]["median"]
                    print(f"ratios prev / new: whole process {_ratio(p['wall_s'], nw['wall_s'])}, "
                          f"report total {_ratio(p['total'], nw['total'])}")
        if args.batch > 0 and not args.ray:  # with --ray, the comparison below runs --jobs J itself
            br = batch(args, td)
            report["batch"] = br
            print(f"\nbatch: {args.batch} meshes of about {args.batch_size} vertices, autorig rig FOLDER --jobs J "
                  "--format glb,json")
            print(f"{'variant':<8}{'jobs':>5}{'wall s':>8}{'whole mesh/s':>14}{'amortised mesh/s':>18}"
                  f"{'1st J done s':>14}{'CPU s/mesh':>12}{'peak RSS MB':>13}  load average")
            for b in br:
                print(f"{b['variant']:<8}{b['jobs']:>5}{b['wall_s']:>8.1f}{b['whole_batch_mesh_per_s']:>14.2f}"
                      f"{b['amortised_mesh_per_s']:>18.2f}{b['first_done_s']:>14.1f}{b['cpu_s_per_mesh']:>12.2f}"
                      f"{b['peak_rss_mb']:>13.0f}  {b['load_average']}")
            print("(CPU s/mesh: user + system seconds of the command and its workers over the meshes, start-up "
                  "included; on J otherwise idle cores the whole batch tends to J / that)")
            by = {(b["variant"], b["jobs"]): b for b in br}
            if "prev" in {b["variant"] for b in br}:
                for j in sorted({1, args.jobs}):
                    p, nw = by[("prev", j)], by[("new", j)]
                    print(f"ratios new / prev, --jobs {j}: whole batch "
                          f"{_ratio(nw['whole_batch_mesh_per_s'], p['whole_batch_mesh_per_s'])}, amortised "
                          f"{_ratio(nw['amortised_mesh_per_s'], p['amortised_mesh_per_s'])}")
            par = by[("new", args.jobs)]
            print(f"throughput target (>= 1 mesh/s with --jobs {args.jobs}): amortised "
                  f"{par['amortised_mesh_per_s']:.2f}, whole batch {par['whole_batch_mesh_per_s']:.2f} -> "
                  f"{'met' if par['amortised_mesh_per_s'] >= 1.0 else 'NOT met'} (amortised), "
                  f"{'met' if par['whole_batch_mesh_per_s'] >= 1.0 else 'NOT met'} (whole batch); "
                  f"peak RSS target (<= 1500 MB per worker): {par['peak_rss_mb']:.0f} MB -> "
                  f"{'met' if par['peak_rss_mb'] <= 1500 else 'NOT met'}")
        if args.ray and args.batch > 0:
            rb = ray_batch(args, td)
            report["ray"] = rb
            print_ray(rb, args)
    print(f"\nload average at end: {load_average()}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
